# VD-RL exactly as the paper prints it (eq. 8-12): every decision k of a drone is
# credited with the step-indexed team reward r_k, the critics descend the squared team
# TD error sum_k A_k^2, and drone n's actor ascends A~_{n,k} = r_k + gamma V_n' - V_n.
# Kept as a documented ablation: it does not learn the paper's world (docs/learning.md).
# The world, networks and step sizes are those of the `paper` preset.
extends: paper
algo:
  name: vdrl
  credit: step
