# "Urban Patio" (Table 5.1): the most out-of-distribution test — brick paving, glare, no
# greenery, man-made structures of many shapes and reflectivities, and distractor chairs of
# other types, colours (some red) and sizes around the target camping chair (Figure 4-2B).
name: urban_patio
description: brick patio, glare, buildings, benches, lamp posts, distractor chairs
layout_seed: 17
ground: {material: brick, colour: [0.55, 0.27, 0.20]}
sky:
  zenith: [0.30, 0.50, 0.88]
  horizon: [0.80, 0.84, 0.90]
  sun_elevation_deg: [15, 45]
  sun_intensity: [1.0, 1.35]
  ambient: [0.3, 0.45]
  glare: [0.15, 0.5]
  shadow_strength: [0.45, 0.65]
fog: {density: [0.002, 0.005]}
wind: {sigma: [0.05, 0.25], tau: 1.5}
groups:
  - kind: building
    count: 8
    ring: [20, 45]
    min_spacing: 20
    params:
      wall_colours: [[0.62, 0.35, 0.28], [0.75, 0.72, 0.66], [0.45, 0.45, 0.48]]
      metal_panel_probability: 0.8
  - kind: metal_structure
    count: 2
    ring: [10, 18]
    min_spacing: 8
  - kind: lamp_post
    count: 8
    ring: [4, 16]
  - kind: bench
    count: 6
    ring: [5, 15]
  - kind: chair   # distractors, re-arranged every flight
    count: [4, 7]
    ring: [2.6, 6.0]
    min_spacing: 1.2
    fixed_layout: false
    params:
      styles: [camping, patio, stool]
      scale_range: [0.7, 1.3]
      colours: [[0.80, 0.06, 0.06], [0.65, 0.05, 0.08], [0.10, 0.25, 0.70], [0.10, 0.45, 0.15], [0.90, 0.85, 0.20], [0.15, 0.15, 0.15], [0.92, 0.92, 0.92]]
