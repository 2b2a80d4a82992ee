# The paper's scenario with the usual dB-to-linear conversion (kappa = 10) and the
# printed shadowing values read as variances (sigma = 2.9 and 5.81 dB), docs/model.md section 2.5.
# Everything else as in paper.yaml.
world:
  n_drones: 5
  n_clusters: 10
  users_per_cluster: 30
  area_radius: 7500.0
  service_radius: 300.0
  altitude_base: 200.0
  altitude_step: 20.0
  speed: 30.0
  mission_time: 1200.0
  max_steps: 8
channel:
  convention: physical     # kappa = 10, sigma_LoS = 2.9 dB, sigma_NLoS = 5.81 dB
  carrier_hz: 2.0e9
  tx_power_dbm: 20.0
  noise_dbm_per_hz: -170.0
  bandwidth_hz: 1.0e6
  los_a: 12.08
  los_b: 0.11
  mu_los_db: 1.6
  mu_nlos_db: 23.0
tasks:
  p_min: 0.5
  p_max: 1.0
  peak_min: 0.0
  peak_max: 1.0
  spread_min: 0.05
  spread_max: 0.3
  bits_min: 2.0e8
  bits_max: 2.0e9
  mode: fixed
network:
  actor_hidden: [64, 64]   # two hidden layers of 64, tanh; state [one_hot(l), tau/T, k/K]
  critic_hidden: [64, 64]
  activation: tanh
  init: lecun_normal
  actor_out_scale: 0.01
  critic_out_scale: 1.0
  mixer_embed: 32          # QMIX only
  mixer_hyper_hidden: 64
train:
  iterations: 2000
  episodes_per_iteration: 1  # as in the paper
  actor_lr: 1.0e-2         # VD-RL's pick of the step-size sweep (docs/learning.md)
  critic_lr: 3.0e-3
  lr_schedule: inverse     # alpha_i = alpha_0 / (1 + i / lr_decay_iterations)
  lr_decay_iterations: 1000.0
  optimizer: adam
  entropy_coef: 0.0
  eval_episodes: 100
# The algorithm: `uavmeta train --algo NAME` sets algo.name. Only the name is given here,
# so every algorithm runs with its own defaults (src/uavmeta/config.py); VD-RL's are
# credit: wall_time, gamma: 1.0, lam: 0.95 (docs/learning.md).
algo:
  name: vdrl
