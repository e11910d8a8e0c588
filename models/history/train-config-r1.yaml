# Training configuration of the shipped policy (models/policy.safetensors):
#   microbot train --config models/train-config.yaml --out runs/mine
# Any other TrainConfig field keeps its default (planner/train/config.py); the network sizes
# (SI 3.1) would nest under `network:`, e.g. `network: {sensor_width: 11}`.
gamma: 0.9
actor_lr: 1.0e-4
critic_lr: 3.0e-4
success_radius: 2.0
preactivation_l2: 1.0e-2
mirror: true
ou_sigma: 0.2
ou_theta: 1.0
random_action_prob: 0.1
eval_every: 2500
log_every: 250
total_updates: 15357   # the shipped run was stopped here, by hand, after 26 min
threads: 2            # r1 itself ran on 1 thread, beside a second training run
