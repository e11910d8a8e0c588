# Run D (not shipped; models/MODEL_CARD.md, "Run D"): the shipped config with the residual
# gate `clear` and two blocked training vessels whose episodes the global layer's path guide
# flies as demonstrations:
#   microbot train --config models/history/train-config-blocked.yaml --out runs/blocked \
#       --time-budget 3000
frame: goal-aligned
sensor_rule: feasible
action: residual
residual_base: potential
residual_gate: clear          # the residual (and the field) only while the way to the goal is blocked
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
  - blocked:data/train-r12-f10.yaml   # goals behind the vessel's cells, flown by the
  - blocked:data/train-r25-f10.yaml   # global layer's path round them (planner/train/guide.py)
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
