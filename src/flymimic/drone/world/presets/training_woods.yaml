# The training distribution (Table 5.1, "Training Woods"): the wooded area where the
# ~100 demonstration runs were collected, across seasons (Figure 4-2C).
name: training_woods
description: mixed woods around a clearing; summer, fall and winter-snow variants
layout_seed: 11
ground: {material: leaves, colour: [0.30, 0.27, 0.15]}
sky:
  zenith: [0.36, 0.55, 0.85]
  horizon: [0.74, 0.80, 0.86]
  sun_elevation_deg: [20, 60]
  sun_intensity: [0.7, 1.1]
  ambient: [0.35, 0.5]
  shadow_strength: [0.25, 0.45]
fog: {density: [0.006, 0.014]}
wind: {sigma: [0.03, 0.2], tau: 2.0}
approach_heading_deg: [150, 210]   # the demonstrations approach from roughly one side
groups:
  - kind: tree
    count: 130
    ring: [5, 55]
    min_spacing: 2.2
    params:
      kinds: [broadleaf, broadleaf, conifer]
      canopy_colours: [[0.16, 0.38, 0.12], [0.22, 0.45, 0.14], [0.12, 0.30, 0.10]]
  - kind: bush
    count: 40
    ring: [4, 35]
    params: {colours: [[0.20, 0.38, 0.12], [0.26, 0.42, 0.15]]}
  - kind: rock
    count: 12
    ring: [3, 25]
variants:
  summer:
    ground: {material: grass, colour: [0.24, 0.40, 0.13]}
  fall:
    ground: {material: leaves, colour: [0.45, 0.30, 0.13]}
    groups:
      - kind: tree
        params:
          kinds: [broadleaf, broadleaf, conifer]
          canopy_colours: [[0.70, 0.35, 0.08], [0.60, 0.20, 0.06], [0.72, 0.55, 0.12], [0.12, 0.30, 0.10]]
      - kind: bush
        params: {colours: [[0.55, 0.32, 0.10], [0.40, 0.25, 0.10]]}
  winter:
    ground: {material: snow, colour: [0.90, 0.92, 0.95]}
    sky: {zenith: [0.55, 0.62, 0.72], horizon: [0.82, 0.84, 0.87], sun_intensity: [0.5, 0.8], ambient: [0.5, 0.65]}
    groups:
      - kind: tree
        params:
          kinds: [bare, bare, conifer]
          trunk_colour: [0.12, 0.10, 0.08]
          canopy_colours: [[0.10, 0.22, 0.10]]
      - kind: bush
        params: {colours: [[0.25, 0.20, 0.15]]}
variant_weights: {summer: 1.0, fall: 1.0, winter: 1.0}
