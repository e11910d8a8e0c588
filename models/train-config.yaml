# The shipped policy: the local layer's three stages in the loop (issue 26), fine-tuned from
# run C's network (models/history/policy-r3.safetensors, the same tensors as r2):
#   microbot train --config models/train-config.yaml --out runs/staged
#   microbot train --export runs/staged/snapshots/policy-NNNNNN.safetensors --out models
# Where the way to the goal is blocked in the image, the network sees stage (a)'s sub-goal and
# its bounded output is added to the potential law toward it; where clear, greedy's turn
# (planner/local/stages.py). Every occluded episode is flown by a guide that knows the cell
# (planner/train/guide.py), stored as demonstrations. docs/method.md §5. Any other TrainConfig
# field keeps its default.
init_policy: models/history/policy-r3.safetensors
frame: goal-aligned
sensor_rule: feasible
action: residual
residual_base: potential
local_detour: sensor     # stage (a) moves the sub-goal round what blocks, as in flight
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
snapshots: true
threads: 1
