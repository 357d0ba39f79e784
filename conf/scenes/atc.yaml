# The paper's ATC region (-38 < x < 13, -11 < y < 15, metres) and its five pillars.
# Pillar x-extents and reference points are the authors'; the y-extents are not
# published: each pillar is given 1 m in y, centred on its reference point.
name: atc
ray_direction: [0.0, 1.0]
boundary:
- [-38.0, -11.0]
- [13.0, -11.0]
- [13.0, 15.0]
- [-38.0, 15.0]
obstacles:
- name: pillar1
  polygon:
  - [-30.9, 0.28]
  - [-29.65, 0.28]
  - [-29.65, 1.28]
  - [-30.9, 1.28]
  reference_point: [-30.4, 0.78]
- name: pillar2
  polygon:
  - [-22.3, 0.07]
  - [-20.23, 0.07]
  - [-20.23, 1.07]
  - [-22.3, 1.07]
  reference_point: [-21.36, 0.57]
- name: pillar3
  polygon:
  - [-14.12, 9.0]
  - [-12.88, 9.0]
  - [-12.88, 10.0]
  - [-14.12, 10.0]
  reference_point: [-13.68, 9.5]
- name: pillar4
  polygon:
  - [-7.29, -0.36]
  - [-5.27, -0.36]
  - [-5.27, 0.64]
  - [-7.29, 0.64]
  reference_point: [-6.61, 0.14]
- name: pillar5
  polygon:
  - [2.13, -0.52]
  - [3.22, -0.52]
  - [3.22, 0.48]
  - [2.13, 0.48]
  reference_point: [2.5, -0.02]
