# made by: python -m topotorch.cli.eth_ucy_scene '<obstacles>/crowds_zara.txt' --out conf/scenes/eth_ucy_zara.yaml --name eth_ucy_zara --ray 0 1 --source 'pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/crowds_zara.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)' --comment 'For zara1/test/crowds_zara01.txt and zara2/test/crowds_zara02.txt (one obstacle file for zara01/02/03).' --comment 'Every segment is a wall joined to the top or left bound (the building'"'"'s front, lines 4-6 and 7; the two sides of a doorway, lines 1, 2): none is a hole.' --comment 'The circle (obstacle 1) sits in the doorway, 0.02 m from either side wall (lines 1, 2): no path passes between it and the building, so the region is simply connected and zara has one homotopy class.' --comment 'Its ray points up (+y) through the closed doorway to the top bound (5.3 m), where no path can cross it, so every track has the empty word (): topology is inert here, as it should be.' --comment 'A ray pointing down would cross the sidewalk at x = 11.0 m and its letter would only say which way a pedestrian walked past that line, not a homotopy class.'
# source: pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/crowds_zara.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)
# For zara1/test/crowds_zara01.txt and zara2/test/crowds_zara02.txt (one obstacle file for zara01/02/03).
# Every segment is a wall joined to the top or left bound (the building's front, lines 4-6 and 7; the two sides of a doorway, lines 1, 2): none is a hole.
# The circle (obstacle 1) sits in the doorway, 0.02 m from either side wall (lines 1, 2): no path passes between it and the building, so the region is simply connected and zara has one homotopy class.
# Its ray points up (+y) through the closed doorway to the top bound (5.3 m), where no path can cross it, so every track has the empty word (): topology is inert here, as it should be.
# A ray pointing down would cross the sidewalk at x = 11.0 m and its letter would only say which way a pedestrian walked past that line, not a homotopy class.
# what each line of the obstacle file became:
#   bounds, lines 9, 11, 12, 10: the region boundary (4 vertices)
#   line 1: an open chain (11.989, 8.48) - (11.989, 13.997) (thickness 1): a wall, not an obstacle; its ends lie 1.94 m and 0.00 m from the bounds or another segment
#   line 2: an open chain (10.046, 8.48) - (10.046, 13.997) (thickness 1): a wall, not an obstacle; its ends lie 1.07 m and 0.00 m from the bounds or another segment
#   lines 6, 4, 5: an open chain (9.385, 13.997) - (9.385, 9.318) - (1.07, 9.318) - (1.07, 13.997) (thickness 1): a wall, not an obstacle; its ends lie 0.00 m and 0.00 m from the bounds or another segment
#   line 7: an open chain (1.07, 11) - (-0.374, 11) (thickness 1): a wall, not an obstacle; its ends lie 0.00 m and 0.00 m from the bounds or another segment
#   line 3: circle centre (11.018, 8.68) radius 0.95 -> obstacle 1 'circle_line3', the circumscribed regular 16-gon (vertices 0.9686 m from the centre), reference point the centre
name: eth_ucy_zara
ray_direction: [0.0, 1.0]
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
