# ETH / UCY pedestrians in the BIWI obsmat.txt layout (frame, id, x, z, y, vx, vz, vy;
# metres; 2.5 annotations a second) with a scene YAML of your making.
#   python train.py dataset=eth_ucy dataset.path=seq_eth/obsmat.txt dataset.scene=eth.yaml
#   python train.py experiment=eth_ucy_8_12 dataset.path=... dataset.scene=...   # 8 in, 12 out
defaults:
  - eth_ucy_schema
  - _self_
path: ???                       # an obsmat.txt, or a list of them
scene: ???                      # region boundary, obstacles, rays
fps: 2.5                        # annotations a second
frame_step: auto                # video frames per annotation (ETH 10, Hotel 6); auto: the most common step
filters: none                   # scene | paper | none: every pedestrian with two annotations or more
n_steps: 20                     # 8 s at dt = 0.4 s
time_base: fixed_rate
dt: 0.4
split: random
n_train: null
n_test: null
test_fraction: 0.2
val_fraction: 0.1
n_val: null
seed: ${seed}
test_seed: null
