#!/bin/sh
# Regenerate conf/scenes/eth_ucy_{hotel,zara,eth}.yaml, and the variants eth_ucy_hotel_east.yaml
# and eth_ucy_zara_down.yaml (rays across the walkway), from the ETH/UCY obstacle files
# (the folder of biwi_hotel.txt, crowds_zara.txt, biwi_eth.txt): sh scripts/eth_ucy_scenes.sh <obstacles>
set -e
O=$1
# the --source line of a converted file: src <obstacle file>
src() {
  echo "pedro-mgb/pedestrian-arc-lstm-smf @ 1b9fbe6c89c74dc706fd8d3b11ea08977ba2c1d3, datasets_utils/environment/$1 (MIT, (c) 2021 Pedro Bilro); world frame of the Social-GAN files (metres)"
}
python -m topotorch.cli.eth_ucy_scene "$O/biwi_hotel.txt" --out conf/scenes/eth_ucy_hotel.yaml \
  --name eth_ucy_hotel --ray -1 0 \
  --source "$(src biwi_hotel.txt)" \
  --comment "For hotel/test/biwi_hotel.txt (the BIWI hotel scene). Obstacles: the bench (1) and three posts (2-4), all near x = -0.9 m in a column along y." \
  --comment "Rays point along -x (west): from each post and the bench 4.5-5.1 m to the bounds, through the strip west of the column where few tracks are; they cross no other obstacle." \
  --comment "A ray along +y or -y would run through the other posts; one along +x crosses the main walkway (x 0..4), where nearly every track walks, so its letters would say where along the corridor a track was, not on which side of a post it passed." \
  --comment "The two walls (lines 8, 9) run from the bottom bound to 6 cm of the top bound, at the scene's edge: no track lies beyond them, so they make no homotopy class." \
  --comment "The bench lies 0.10-0.12 m from the bottom bound: no path passes between them within the region."
python -m topotorch.cli.eth_ucy_scene "$O/crowds_zara.txt" --out conf/scenes/eth_ucy_zara.yaml \
  --name eth_ucy_zara --ray 0 1 \
  --source "$(src crowds_zara.txt)" \
  --comment "For zara1/test/crowds_zara01.txt and zara2/test/crowds_zara02.txt (one obstacle file for zara01/02/03)." \
  --comment "Every segment is a wall joined to the top or left bound (the building's front, lines 4-6 and 7; the two sides of a doorway, lines 1, 2): none is a hole." \
  --comment "The circle (obstacle 1) sits in the doorway, 0.02 m from either side wall (lines 1, 2): no path passes between it and the building, so the region is simply connected and zara has one homotopy class." \
  --comment "Its ray points up (+y) through the closed doorway to the top bound (5.3 m), where no path can cross it, so every track has the empty word (): topology is inert here, as it should be." \
  --comment "A ray pointing down would cross the sidewalk at x = 11.0 m and its letter would only say which way a pedestrian walked past that line, not a homotopy class."
python -m topotorch.cli.eth_ucy_scene "$O/biwi_hotel.txt" --out conf/scenes/eth_ucy_hotel_east.yaml \
  --name eth_ucy_hotel_east --ray 1 0 \
  --source "$(src biwi_hotel.txt)" \
  --comment "A variant of eth_ucy_hotel.yaml (same obstacles, walls and bounds) with every ray pointing east (+x), 6.0-6.5 m from the bench and the posts to the east bound." \
  --comment "They cross no other obstacle, but they cross the main walkway (x 0..4), where nearly every track walks, and the wall of line 8 (x = 4.4-4.7), which is not an obstacle." \
  --comment "So a letter k says that a window crossed the line y = y_k east of obstacle k (the bench at y = -8.9, the posts at -5.1, -1.8, 1.9): +k southward, -k northward." \
  --comment "A track walking the corridor collects one letter per obstacle line it passes east of, so a word says which way and how far along the corridor a window went, and that it passed east of those posts, not west of them (that gives no letter)." \
  --comment "These are homotopy classes of the region with the four holes, but most of their spread is the walk's direction and length, as with Grand Central's gc_virtual.yaml; eth_ucy_hotel.yaml keeps the rays where few tracks cross."
python -m topotorch.cli.eth_ucy_scene "$O/crowds_zara.txt" --out conf/scenes/eth_ucy_zara_down.yaml \
  --name eth_ucy_zara_down --ray 0 -1 \
  --source "$(src crowds_zara.txt)" \
  --comment "A variant of eth_ucy_zara.yaml (same obstacle, walls and bounds) with the circle's ray pointing down (-y), 9.1 m from its centre (11.018, 8.68) to the bottom bound." \
  --comment "The ray crosses no other obstacle; it crosses the whole sidewalk along the line x = 11.018 m, below the doorway." \
  --comment "The circle stands 0.02 m from both sides of the doorway (lines 1, 2), which are walls, not obstacles: no path passes between it and the building, so the real region is simply connected and has one class." \
  --comment "Here the letter only says that a window crossed the line x = 11.018 m below the circle and which way: (1) walking west (-x), (-1) walking east, () not crossing (or crossing and coming back)." \
  --comment "It is the walking direction past that line, not which side of the circle a pedestrian passed; eth_ucy_zara.yaml, ray up the closed doorway, gives every window ()."
python -m topotorch.cli.eth_ucy_scene "$O/biwi_eth.txt" --out conf/scenes/eth_ucy_eth.yaml \
  --name eth_ucy_eth --ray 0 1 \
  --source "$(src biwi_eth.txt)" \
  --comment "For eth/test/biwi_eth.txt. Every line is a wall (an open chain): no obstacle, the bounds only, and one class ()." \
  --comment "The other five walls reach the bounds or another wall (within 0.26 m) at one end at least. The short segment of line 6 (0.8 m long, at x = -6.6 m, y 12.9..13.7) stands free, 0.7-0.9 m from the left bound;" \
  --comment "no track comes within 1.5 m of it, so as an obstacle it would add a letter no window has: left out like the other walls. The ray direction is unused."
