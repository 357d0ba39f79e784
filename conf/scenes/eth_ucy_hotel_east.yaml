# made by: python -m topotorch.cli.eth_ucy_scene '<obstacles>/biwi_hotel.txt' --out conf/scenes/eth_ucy_hotel_east.yaml --name eth_ucy_hotel_east --ray 1 0 --source 'pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/biwi_hotel.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)' --comment 'A variant of eth_ucy_hotel.yaml (same obstacles, walls and bounds) with every ray pointing east (+x), 6.0-6.5 m from the bench and the posts to the east bound.' --comment 'They cross no other obstacle, but they cross the main walkway (x 0..4), where nearly every track walks, and the wall of line 8 (x = 4.4-4.7), which is not an obstacle.' --comment 'So a letter k says that a window crossed the line y = y_k east of obstacle k (the bench at y = -8.9, the posts at -5.1, -1.8, 1.9): +k southward, -k northward.' --comment 'A track walking the corridor collects one letter per obstacle line it passes east of, so a word says which way and how far along the corridor a window went, and that it passed east of those posts, not west of them (that gives no letter).' --comment 'These are homotopy classes of the region with the four holes, but most of their spread is the walk'"'"'s direction and length, as with Grand Central'"'"'s gc_virtual.yaml; eth_ucy_hotel.yaml keeps the rays where few tracks cross.'
# source: pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/biwi_hotel.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)
# A variant of eth_ucy_hotel.yaml (same obstacles, walls and bounds) with every ray pointing east (+x), 6.0-6.5 m from the bench and the posts to the east bound.
# They cross no other obstacle, but they cross the main walkway (x 0..4), where nearly every track walks, and the wall of line 8 (x = 4.4-4.7), which is not an obstacle.
# So a letter k says that a window crossed the line y = y_k east of obstacle k (the bench at y = -8.9, the posts at -5.1, -1.8, 1.9): +k southward, -k northward.
# A track walking the corridor collects one letter per obstacle line it passes east of, so a word says which way and how far along the corridor a window went, and that it passed east of those posts, not west of them (that gives no letter).
# These are homotopy classes of the region with the four holes, but most of their spread is the walk's direction and length, as with Grand Central's gc_virtual.yaml; eth_ucy_hotel.yaml keeps the rays where few tracks cross.
# what each line of the obstacle file became:
#   bounds, lines 11, 13, 14, 12: the region boundary (4 vertices)
#   lines 1, 2, 3, 4: a closed chain of 4 segments -> obstacle 1 'chain_line1', a polygon of 4 vertices
#   line 8: an open chain (4.685, -10.387) - (4.416, 3.583) (thickness 1): a wall, not an obstacle; its ends lie 0.00 m and 0.06 m from the bounds or another segment
#   line 9: an open chain (-3.706, -10.04) - (-3.253, 5.034) (thickness 1): a wall, not an obstacle; its ends lie 0.00 m and 0.06 m from the bounds or another segment
#   line 5: circle centre (-0.957, -5.126) radius 0.2 -> obstacle 2 'circle_line5', the circumscribed regular 16-gon (vertices 0.2039 m from the centre), reference point the centre
#   line 6: circle centre (-0.819, -1.76) radius 0.2 -> obstacle 3 'circle_line6', the circumscribed regular 16-gon (vertices 0.2039 m from the centre), reference point the centre
#   line 7: circle centre (-0.857, 1.917) radius 0.2 -> obstacle 4 'circle_line7', the circumscribed regular 16-gon (vertices 0.2039 m from the centre), reference point the centre
name: eth_ucy_hotel_east
ray_direction: [1.0, 0.0]
boundary:
- [-6.134, -9.94]
- [-5.149, 5.45]
- [5.686, 3.402]
- [4.98, -10.4]
obstacles:
- name: chain_line1
  polygon:
  - [-0.618, -10.065]
  - [-0.719, -7.755]
  - [-1.306, -7.737]
  - [-1.301, -10.015]
  reference_point: [-0.9847162503230489, -8.921746951426272]
- name: circle_line5
  polygon:
  - [-0.7569999999999999, -5.086217526524068]
  - [-0.7874481869954852, -5.012709100529896]
  - [-0.8437091005298957, -4.956448186995486]
  - [-0.9172175265240683, -4.926]
  - [-0.9967824734759315, -4.926]
  - [-1.0702908994701041, -4.956448186995486]
  - [-1.1265518130045147, -5.012709100529896]
  - [-1.157, -5.086217526524068]
  - [-1.157, -5.165782473475932]
  - [-1.1265518130045147, -5.239290899470104]
  - [-1.0702908994701044, -5.295551813004515]
  - [-0.9967824734759316, -5.3260000000000005]
  - [-0.9172175265240683, -5.3260000000000005]
  - [-0.8437091005298958, -5.295551813004515]
  - [-0.7874481869954852, -5.239290899470105]
  - [-0.757, -5.165782473475932]
  reference_point: [-0.957, -5.126]
- name: circle_line6
  polygon:
  - [-0.619, -1.7202175265240685]
  - [-0.6494481869954852, -1.6467091005298957]
  - [-0.7057091005298957, -1.5904481869954852]
  - [-0.7792175265240684, -1.56]
  - [-0.8587824734759315, -1.56]
  - [-0.9322908994701042, -1.5904481869954852]
  - [-0.9885518130045147, -1.6467091005298957]
  - [-1.019, -1.7202175265240682]
  - [-1.019, -1.7997824734759316]
  - [-0.9885518130045147, -1.8732908994701043]
  - [-0.9322908994701042, -1.9295518130045148]
  - [-0.8587824734759316, -1.96]
  - [-0.7792175265240684, -1.96]
  - [-0.7057091005298957, -1.9295518130045148]
  - [-0.6494481869954852, -1.8732908994701043]
  - [-0.619, -1.7997824734759318]
  reference_point: [-0.819, -1.76]
- name: circle_line7
  polygon:
  - [-0.657, 1.9567824734759316]
  - [-0.6874481869954853, 2.0302908994701045]
  - [-0.7437091005298957, 2.086551813004515]
  - [-0.8172175265240684, 2.117]
  - [-0.8967824734759315, 2.117]
  - [-0.9702908994701043, 2.086551813004515]
  - [-1.0265518130045148, 2.0302908994701045]
  - [-1.057, 1.9567824734759318]
  - [-1.057, 1.8772175265240685]
  - [-1.0265518130045148, 1.8037091005298957]
  - [-0.9702908994701043, 1.7474481869954852]
  - [-0.8967824734759317, 1.717]
  - [-0.8172175265240684, 1.717]
  - [-0.7437091005298957, 1.7474481869954852]
  - [-0.6874481869954853, 1.8037091005298957]
  - [-0.657, 1.8772175265240683]
  reference_point: [-0.857, 1.917]
