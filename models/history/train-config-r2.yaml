# Residual over the potential field, gated on what is ahead (issue 11, point 4):
#   microbot train --config models/train-config.yaml --out runs/potential
# μ(s) = potential(s) + gate(s)·ρ·tanh(f_θ(s)) limited to the unit disk: the potential
# controller's law computed from the same image, f_θ's output layer started at zero, and the
# correction acting only while a voxel ahead is occupied (an empty view flies the base alone,
# i.e. greedy). Every occluded episode is flown by a guide that knows the cell
# (planner/train/guide.py), stored as demonstrations. docs/method.md §5. Any other TrainConfig
# field keeps its default. The shipped file is this run's snapshot with the gate then set to
# `clear` (scripts/set_residual_gate.py; models/MODEL_CARD.md).
frame: goal-aligned
sensor_rule: feasible
action: residual
residual_base: potential
residual_gate: ahead
residual_scale: 1.0      # enough authority to hold a heading ~60° off the goal line round a cell
actor_warmup: 1000       # critic-only updates before the actor moves off the potential law
collision_cost: 0.1      # per control step with a collision
guide_prob: 1.0          # every occluded episode flown by the detour guide: demonstrations
demo_bc: 30.0            # behaviour cloning on them (Nair et al. 2018) ...
demo_q_filter: false     # ... without the Q-filter: an anchor while the critic is still wrong
environments:
  - data/train-r50-f05.yaml
  - data/train-r50-f10.yaml
  - data/train-r25-f10.yaml
  - data/train-r12-f10.yaml
  - data/train-r50-f00.yaml
  - occluded             # a goal 12-30 a away hidden behind one cell
  - occluded
  - occluded             # (no free space: with the gate an empty view has nothing to learn)
gamma: 0.9
actor_lr: 3.0e-5
critic_lr: 3.0e-4
success_radius: 2.0
preactivation_l2: 0.1    # a pull toward the base law
mirror: true
ou_sigma: 0.2
ou_theta: 1.0
random_action_prob: 0.1
log_every: 100
eval_every: 1000
checkpoint_every: 150   # candidates to pick from by the training-world evaluation
threads: 1
