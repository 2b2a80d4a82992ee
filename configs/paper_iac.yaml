# IAC (one shared network, as the paper runs it) on the paper's world at its own pick of the step-size sweep that every
# learner gets (docs/learning.md, The step-size sweep): actor 3.0e-3, critic 3.0e-3.
# Everything else, the algorithm's own options included, as `paper` and the defaults.
extends: paper
train:
  actor_lr: 0.003
  critic_lr: 0.003
algo:
  name: iac
