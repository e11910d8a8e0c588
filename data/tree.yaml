# The default bifurcating tree (docs/method.md §2, kind: tree): a root of radius 25 a and length
# 150 a along +z from the origin, three generations of splits (Murray's law radii r / 2^(1/3),
# each child 0.8 × its parent's length, ±35° from the parent's direction in a plane turned by a
# seeded random angle): 15 segments, 8 leaves. 10 % of the lumen is filled with red blood cells.
vessel:
  kind: tree
  generations: 3
  root_radius: 25
  root_length: 150
  length_ratio: 0.8
  angle: 35
  seed: 0
rbc:
  volume_fraction: 0.10
  scale: [1.5, 2.0]
  seed: 1
# start and target default to 1 a inside the root's open end and the first leaf's.
