# "Alternative Woods" (Table 5.1): a neighbouring part of the woods — another tree layout
# and density and another background (a dark conifer stand and a fallen-log line).
name: alternative_woods
description: denser, conifer-rich woods with a different layout and background
layout_seed: 29
ground: {material: leaves, colour: [0.36, 0.30, 0.16]}
sky:
  zenith: [0.40, 0.58, 0.82]
  horizon: [0.78, 0.82, 0.84]
  sun_elevation_deg: [15, 50]
  sun_intensity: [0.6, 1.0]
  ambient: [0.3, 0.45]
  shadow_strength: [0.3, 0.5]
fog: {density: [0.01, 0.02]}
wind: {sigma: [0.03, 0.2], tau: 2.0}
approach_heading_deg: [0, 360]
groups:
  - kind: tree
    count: 190
    ring: [4.5, 50]
    min_spacing: 1.8
    params:
      kinds: [conifer, conifer, broadleaf]
      height: [8, 16]
      canopy_colours: [[0.08, 0.24, 0.10], [0.14, 0.32, 0.12], [0.40, 0.42, 0.12]]
  - kind: bush
    count: 60
    ring: [3.5, 30]
    params: {radius: [0.3, 0.7], colours: [[0.30, 0.36, 0.14], [0.18, 0.28, 0.10]]}
  - kind: rock
    count: 25
    ring: [3, 20]
    params: {colour: [0.32, 0.30, 0.28]}
