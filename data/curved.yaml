# Fig. 4I of the paper: curved vessel, axis (0, r1 cos(k1 z), z), section radius
# r0 cos(k2 z) + r_avg, 10 % of its volume filled with red blood cells. Lengths in a = 0.5 µm.
vessel:
  kind: curved
  length: 500
  k1: 0.05
  k2: 0.02
  r0: 10
  r1: 15
  r_avg: 25
rbc:
  volume_fraction: 0.10
  scale: [1.5, 2.0]
  seed: 8
robot:
  v_sp: 100        # a/τ
  r_vw: 1          # a, tightest turn
  d_t: 1.3333333   # a²/τ
  d_r: 1.0         # 1/τ
  control_dt: 0.02 # τ
  substeps: 100
  noise: true
# start and target default to the axis 1 a inside each end:
# (0, 15 cos(0.05), 1) = (0, 14.981, 1) and (0, 15 cos(24.95), 499) = (0, 14.750, 499).
