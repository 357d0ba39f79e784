# made by: python -m topotorch.cli.eth_ucy_scene '<obstacles>/biwi_eth.txt' --out conf/scenes/eth_ucy_eth.yaml --name eth_ucy_eth --ray 0 1 --source 'pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/biwi_eth.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)' --comment 'For eth/test/biwi_eth.txt. Every line is a wall (an open chain): no obstacle, the bounds only, and one class ().' --comment 'The other five walls reach the bounds or another wall (within 0.26 m) at one end at least. The short segment of line 6 (0.8 m long, at x = -6.6 m, y 12.9..13.7) stands free, 0.7-0.9 m from the left bound;' --comment 'no track comes within 1.5 m of it, so as an obstacle it would add a letter no window has: left out like the other walls. The ray direction is unused.'
# source: pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/biwi_eth.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)
# For eth/test/biwi_eth.txt. Every line is a wall (an open chain): no obstacle, the bounds only, and one class ().
# The other five walls reach the bounds or another wall (within 0.26 m) at one end at least. The short segment of line 6 (0.8 m long, at x = -6.6 m, y 12.9..13.7) stands free, 0.7-0.9 m from the left bound;
# no track comes within 1.5 m of it, so as an obstacle it would add a letter no window has: left out like the other walls. The ray direction is unused.
# what each line of the obstacle file became:
#   bounds, lines 16, 18, 19, 17: the region boundary (4 vertices)
#   lines 3, 8, 9, 10, 1: an open chain (-0.816, -9.595) - (-0.793, -0.595) - (2.83, 1.421) - (10.952, 2.18) - (14.167, -0.727) - (14.216, 4.893) (thickness 1): a wall, not an obstacle; its ends lie 0.00 m and 0.23 m from the bounds or another segment
#   line 2: an open chain (14.222, 6.359) - (14.098, 13) (thickness 1): a wall, not an obstacle; its ends lie 0.26 m and 0.04 m from the bounds or another segment
#   lines 14, 13, 12, 11, 4: an open chain (14.58, 12.995) - (12.963, 12.888) - (12.857, 9.763) - (1.576, 9.677) - (-0.683, 12.656) - (-0.712, 19.923) (thickness 1): a wall, not an obstacle; its ends lie 0.10 m and 0.00 m from the bounds or another segment
#   line 5: an open chain (-6.853, -1.273) - (-6.834, -10.472) (thickness 1): a wall, not an obstacle; its ends lie 2.14 m and 0.00 m from the bounds or another segment
#   line 6: an open chain (-6.567, 12.873) - (-6.599, 13.686) (thickness 1): a wall, not an obstacle; its ends lie 0.85 m and 0.73 m from the bounds or another segment
#   line 7: an open chain (-6.536, 17.531) - (-6.49, 21.161) (thickness 1): a wall, not an obstacle; its ends lie 0.36 m and 0.00 m from the bounds or another segment
name: eth_ucy_eth
ray_direction: [0.0, 1.0]
boundary:
- [-10.095, -10.941]
- [-6.49, 21.161]
- [14.782, 16.604]
- [14.087, -7.433]
obstacles: []
