# Residual policy in the goal-aligned frame with feasibility voxels (issue 11, point 4), run 2:
#   microbot train --config models/train-config-residual.yaml --out runs/residual2
# μ(s) = greedy(goal) + ρ·tanh(f_θ(s)) limited to the unit disk, f_θ's output layer started
# at zero (docs/method.md §5). Any other TrainConfig field keeps its default.
frame: goal-aligned
sensor_rule: feasible
action: residual
residual_scale: 0.5
actor_warmup: 300        # critic-only updates before the actor moves off greedy
collision_cost: 0.02     # per control step with a collision
caps_temporal: 0.0       # implemented; off here (it costs ~18 % of an update)
environments:
  - data/train-r50-f05.yaml
  - data/train-r50-f10.yaml
  - data/train-r25-f10.yaml
  - data/train-r12-f10.yaml
  - data/train-r50-f00.yaml
  - free
  - occluded             # a goal 12-30 a away hidden behind one cell (8 of 32 robots)
  - occluded
gamma: 0.9
actor_lr: 1.0e-4
critic_lr: 3.0e-4
success_radius: 2.0
preactivation_l2: 1.0e-2  # for a residual actor: a pull toward greedy
mirror: true
ou_sigma: 0.2
ou_theta: 1.0
random_action_prob: 0.1
log_every: 100
eval_every: 500
checkpoint_every: 600
threads: 1
# run 2: the same; mirror now also reflects through the plane of p and e2 (e1 -> -e1), which
# run 1 lacked and which lets the actor learn a constant w1 bias (the weave).
