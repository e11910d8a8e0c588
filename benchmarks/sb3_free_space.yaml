# The free-space task of benchmarks/bench_sb3.py, for microbot's trainer (`microbot train
# --config`): the shipped policy's recipe (models/train-config.yaml) on one task, goals
# 2-12 a away with no curriculum, success within 2 a in 30 steps, 32 robots stepped together
# and one gradient update per control step. bench_sb3.py gives SB3 the fields it has an
# equivalent for (see its docstring).
environments: [free]
seed: 0
n_robots: 32
updates_per_step: 1.0
max_steps: 30
success_radius: 2.0
min_distance: 2.0
curriculum_scale: 12.0     # D(k) = 12 a throughout
curriculum_start: 1.0
curriculum_end: 1.0
batch_size: 64
replay_size: 200000
learning_starts: 2000
gamma: 0.9
tau: 0.01
actor_lr: 1.0e-4
critic_lr: 3.0e-4
ou_sigma: 0.2
ou_theta: 1.0
her_ratio: 0.8             # 'future' with k = 4 (SB3: n_sampled_goal = 4)
# microbot-only (no SB3 counterpart):
preactivation_l2: 1.0e-2
mirror: true
random_action_prob: 0.1
threads: 1
log_every: 100
eval_every: 0
checkpoint_every: 1000000000
