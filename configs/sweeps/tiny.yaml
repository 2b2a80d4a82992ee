# A small sweep that runs in a few minutes on 2 cores (docs/scale.md):
#   uavmeta sweep tiny --out runs/sweep-tiny     (or this file by its path)
# 2 algorithms x 2 drone counts = 4 cells, each one Ray task training 3 seeds at once.
algorithms: [vdrl, greedy]
presets: [paper]
n_drones: [2, 3]
seeds: 3
iterations: 100
set:
  - world.n_clusters=4
  - world.users_per_cluster=10
  - world.max_steps=4
  - world.area_radius=3000.0
