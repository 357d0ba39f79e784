# ETH / UCY pedestrians cut into the field's windows (Social-GAN's rules): obs_len +
# pred_len consecutive frames of one file, sliding by one frame step; a pedestrian kept in
# a window only if annotated in all of its frames, a window only if min_peds pedestrians
# are. Files: BIWI obsmat.txt (frame, ped, pos_x, pos_z, pos_y, v_x, v_z, v_y) or the
# 4-column frame ped x y text files. docs/eth_ucy.md has the protocol and the commands.
#   python -m topotorch.cli.describe dataset=eth_ucy dataset.path=seq_hotel/obsmat.txt
#   python train.py experiment=eth_ucy_8_12 dataset.path=seq_hotel/obsmat.txt   # split in time
#   python train.py experiment=eth_ucy_8_12 'dataset.path=[eth.txt,hotel.txt,univ.txt,zara1.txt,zara2.txt]' dataset.split.test_scene=hotel
_target_: topotorch.data.eth_ucy.make_eth_ucy_dataset
defaults:
  - eth_ucy_schema
  - _self_
path: ???                       # a file, or a list of the scenes' files
scene: null                     # a scene YAML (obstacles, rays); null: no obstacles, one class
layout: auto                    # obsmat | xy (frame ped x y) | auto: by the number of fields
fps: 2.5                        # annotations a second (dt = 0.4 s)
frame_step: auto                # video frames per annotation (Hotel 10, ETH's obsmat 6); auto: per file, the most common step
obs_len: 8                      # observed points of a window
pred_len: 12                    # predicted points of a window
min_peds: 2                     # a window is kept if this many pedestrians are in all its frames (the reference; 1: every one)
split:                          # the fields of one topotorch.data.splits.SplitSpec
  method: auto                  # scene: leave test_scene out | time: the last test_fraction of frames tests | auto: scene if test_scene is set
  test_scene: null              # the left-out scene: a file's path, its scene name or a word of it (hotel)
  test_fraction: 0.2            # method=time: the last 20% of each file's frames test
  val_fraction: 0.1             # the last 10% of each training file's frames (before the test part) validate
