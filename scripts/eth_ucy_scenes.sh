#!/bin/sh
# Regenerate conf/scenes/eth_ucy_{hotel,zara,eth}.yaml from the ETH/UCY obstacle files
# (the folder of biwi_hotel.txt, crowds_zara.txt, biwi_eth.txt): sh scripts/eth_ucy_scenes.sh <obstacles>
set -e
O=$1
SRC="pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3"
python -m topotorch.cli.eth_ucy_scene "$O/biwi_hotel.txt" --out conf/scenes/eth_ucy_hotel.yaml \
  --name eth_ucy_hotel --ray -1 0 \
  --source "$SRC, datasets_utils/environment/biwi_hotel.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)" \
  --comment "For hotel/test/biwi_hotel.txt (the BIWI hotel scene). Obstacles: the bench (1) and three posts (2-4), all near x = -0.9 m in a column along y." \
  --comment "Rays point along -x (west): from each post and the bench 4.5-5.1 m to the bounds, through the strip west of the column where few tracks are; they cross no other obstacle." \
  --comment "A ray along +y or -y would run through the other posts; one along +x crosses the main walkway (x 0..4), where nearly every track walks, so its letters would say where along the corridor a track was, not on which side of a post it passed." \
  --comment "The two walls (lines 8, 9) run from the bottom bound to 6 cm of the top bound, at the scene's edge: no track lies beyond them, so they make no homotopy class." \
  --comment "The bench lies 0.10-0.12 m from the bottom bound: no path passes between them within the region."
python -m topotorch.cli.eth_ucy_scene "$O/crowds_zara.txt" --out conf/scenes/eth_ucy_zara.yaml \
  --name eth_ucy_zara --ray 0 1 \
  --source "$SRC, datasets_utils/environment/crowds_zara.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)" \
  --comment "For zara1/test/crowds_zara01.txt and zara2/test/crowds_zara02.txt (one obstacle file for zara01/02/03)." \
  --comment "Every segment is a wall joined to the top or left bound (the building's front, lines 4-6 and 7; the two sides of a doorway, lines 1, 2): none is a hole." \
  --comment "The circle (obstacle 1) sits in the doorway, 0.02 m from either side wall (lines 1, 2): no path passes between it and the building, so the region is simply connected and zara has one homotopy class." \
  --comment "Its ray points up (+y) through the closed doorway to the top bound (5.3 m), where no path can cross it, so every track has the empty word (): topology is inert here, as it should be." \
  --comment "A ray pointing down would cross the sidewalk at x = 11.0 m and its letter would only say which way a pedestrian walked past that line, not a homotopy class."
python -m topotorch.cli.eth_ucy_scene "$O/biwi_eth.txt" --out conf/scenes/eth_ucy_eth.yaml \
  --name eth_ucy_eth --ray 0 1 \
  --source "$SRC, datasets_utils/environment/biwi_eth.txt (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)" \
  --comment "For eth/test/biwi_eth.txt. Every line is a wall (an open chain): no obstacle, the bounds only, and one class ()." \
  --comment "The other five walls reach the bounds or another wall (within 0.26 m) at one end at least. The short segment of line 6 (0.8 m long, at x = -6.6 m, y 12.9..13.7) stands free, 0.7-0.9 m from the left bound;" \
  --comment "no track comes within 1.5 m of it, so as an obstacle it would add a letter no window has: left out like the other walls. The ray direction is unused."
