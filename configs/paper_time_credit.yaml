# The paper's world (paper.yaml) with the learning settings under which VD-RL learns it:
# each decision credited with the team reward earned after it in wall time, the step k in
# the drone's state, no zero-length stays, and a larger actor step. Not SPEC 5's VD-RL:
# docs/learning.md measures why that one does not learn and what each switch does.
# IAC and QMIX take the same network and step-size settings (team_credit is VD-RL's).
extends: paper
network:
  step_feature: true
  exclude_stay: true
train:
  team_credit: time
  actor_lr: 3.0e-3
