# A trunk and two branches (docs/method.md §2, vessel networks; the example network of §9):
# a trunk of radius 20 a from (0, 0, 0) to the junction at (0, 0, 150), then two branches of
# radius 16 a to (±40, 0, 280). Each edge is the round cone between its end spheres, cut flat
# at the three open ends; 10 % of the lumen is filled with red blood cells.
vessel:
  kind: network
  nodes: [[0, 0, 0, 20], [0, 0, 150, 20], [40, 0, 280, 16], [-40, 0, 280, 16]]
  edges: [[0, 1], [1, 2, 16, 16], [1, 3, 16, 16]]
rbc:
  volume_fraction: 0.10
  scale: [1.5, 2.0]
  seed: 0
# start and target default to 1 a inside the first two open ends in node order: the trunk's
# end (0, 0, 1) and the branch toward (40, 0, 280). Give target: to reach the other branch.
