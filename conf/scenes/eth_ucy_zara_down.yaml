# made by: python -m topotorch.cli.eth_ucy_scene '<obstacles>/crowds_zara.txt' --out conf/scenes/eth_ucy_zara_down.yaml --name eth_ucy_zara_down --ray 0 -1 --source 'pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/crowds_zara.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)' --comment 'A variant of eth_ucy_zara.yaml (same obstacle, walls and bounds) with the circle'"'"'s ray pointing down (-y), 9.1 m from its centre (11.018, 8.68) to the bottom bound.' --comment 'The ray crosses no other obstacle; it crosses the whole sidewalk along the line x = 11.018 m, below the doorway.' --comment 'The circle stands 0.02 m from both sides of the doorway (lines 1, 2), which are walls, not obstacles: no path passes between it and the building, so the real region is simply connected and has one class.' --comment 'Here the letter only says that a window crossed the line x = 11.018 m below the circle and which way: (1) walking west (-x), (-1) walking east, () not crossing (or crossing and coming back).' --comment 'It is the walking direction past that line, not which side of the circle a pedestrian passed; eth_ucy_zara.yaml, ray up the closed doorway, gives every window ().'
# source: pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/crowds_zara.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)
# A variant of eth_ucy_zara.yaml (same obstacle, walls and bounds) with the circle's ray pointing down (-y), 9.1 m from its centre (11.018, 8.68) to the bottom bound.
# The ray crosses no other obstacle; it crosses the whole sidewalk along the line x = 11.018 m, below the doorway.
# The circle stands 0.02 m from both sides of the doorway (lines 1, 2), which are walls, not obstacles: no path passes between it and the building, so the real region is simply connected and has one class.
# Here the letter only says that a window crossed the line x = 11.018 m below the circle and which way: (1) walking west (-x), (-1) walking east, () not crossing (or crossing and coming back).
# It is the walking direction past that line, not which side of the circle a pedestrian passed; eth_ucy_zara.yaml, ray up the closed doorway, gives every window ().
# what each line of the obstacle file became:
#   bounds, lines 9, 11, 12, 10: the region boundary (4 vertices)
#   line 1: an open chain (11.989, 8.48) - (11.989, 13.997) (thickness 1): a wall, not an obstacle; its ends lie 1.94 m and 0.00 m from the bounds or another segment
#   line 2: an open chain (10.046, 8.48) - (10.046, 13.997) (thickness 1): a wall, not an obstacle; its ends lie 1.07 m and 0.00 m from the bounds or another segment
#   lines 6, 4, 5: an open chain (9.385, 13.997) - (9.385, 9.318) - (1.07, 9.318) - (1.07, 13.997) (thickness 1): a wall, not an obstacle; its ends lie 0.00 m and 0.00 m from the bounds or another segment
#   line 7: an open chain (1.07, 11) - (-0.374, 11) (thickness 1): a wall, not an obstacle; its ends lie 0.00 m and 0.00 m from the bounds or another segment
#   line 3: circle centre (11.018, 8.68) radius 0.95 -> obstacle 1 'circle_line3', the circumscribed regular 16-gon (vertices 0.9686 m from the centre), reference point the centre
name: eth_ucy_zara_down
ray_direction: [0.0, -1.0]
boundary:
- [-0.374, 13.997]
- [15.58, 13.997]
- [15.58, -0.383]
- [-0.374, -0.383]
obstacles:
- name: circle_line3
  polygon:
  - [11.968, 8.868966749010674]
  - [11.823371111771445, 9.218131772482995]
  - [11.556131772482996, 9.485371111771444]
  - [11.206966749010675, 9.629999999999999]
  - [10.829033250989326, 9.629999999999999]
  - [10.479868227517006, 9.485371111771444]
  - [10.212628888228556, 9.218131772482995]
  - [10.068000000000001, 8.868966749010674]
  - [10.068000000000001, 8.491033250989325]
  - [10.212628888228556, 8.141868227517005]
  - [10.479868227517006, 7.874628888228555]
  - [10.829033250989324, 7.7299999999999995]
  - [11.206966749010675, 7.7299999999999995]
  - [11.556131772482996, 7.874628888228555]
  - [11.823371111771445, 8.141868227517005]
  - [11.968, 8.491033250989323]
  reference_point: [11.018, 8.68]
