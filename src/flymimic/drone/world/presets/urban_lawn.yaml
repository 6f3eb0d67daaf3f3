# "Urban Lawn" (Table 5.1): a piece of campus lawn — grass and a couple of trees against
# buildings with windows, large reflective metal structures and the hard shadows they cast.
name: urban_lawn
description: campus lawn, a few trees, buildings, metal structures, hard shadows
layout_seed: 5
ground: {material: grass, colour: [0.28, 0.48, 0.16]}
sky:
  zenith: [0.28, 0.50, 0.90]
  horizon: [0.70, 0.80, 0.92]
  sun_elevation_deg: [25, 65]
  sun_intensity: [0.9, 1.3]
  ambient: [0.3, 0.42]
  shadow_strength: [0.45, 0.65]
fog: {density: [0.002, 0.006]}
wind: {sigma: [0.05, 0.25], tau: 1.5}
groups:
  - kind: tree
    count: 5
    ring: [8, 22]
    min_spacing: 6
    params: {kinds: [broadleaf], canopy_colours: [[0.18, 0.40, 0.12]]}
  - kind: building
    count: 7
    ring: [32, 55]
    min_spacing: 22
    params:
      wall_colours: [[0.70, 0.66, 0.58], [0.55, 0.40, 0.32], [0.80, 0.80, 0.78]]
      metal_panel_probability: 0.6
  - kind: metal_structure
    count: 3
    ring: [12, 25]
    min_spacing: 8
  - kind: lamp_post
    count: 6
    ring: [6, 20]
