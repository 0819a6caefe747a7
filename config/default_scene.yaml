# surgical_cut default scene: a liver-like block clamped at its two x end faces.
# Units are SI (metres, seconds, pascals, kilograms). Every key is documented in README.md.
tissue:
  shape:
    type: box            # box | sphere | cylinder | mesh
    size: [0.060, 0.040, 0.020]   # [m] x, y, z extents, centred on `center`
  center: [0.0, 0.0, 0.0]          # [m] in the tissue frame

material:
  youngs_modulus: 10000.0    # [Pa] liver-like: 5-20 kPa
  poisson_ratio: 0.45        # [-] in (-1, 0.5)
  density: 1050.0            # [kg/m^3]
  damping: 2.0               # [1/s] mass-proportional velocity damping

resolution:
  phyxel_spacing: 0.004      # [m] 750 phyxels in the default block (the paper: 800)
  grid_cell: 0.002           # [m] splitting-cubes cell, a few thousand surface cells

# Tissue clamped at both x end faces, so that a piece cut free in the middle can fall.
fixed_region:
  type: end_faces            # end_faces | none
  axis: x
  depth: 0.003               # [m] thickness of each clamped slab

gravity: [0.0, 0.0, -9.81]   # [m/s^2] in the tissue frame

tool:
  # Blade segment in the tool frame [m]: its tip at the frame origin, along the shaft (+z).
  blade:
    start: [0.0, 0.0, 0.0]
    end: [0.0, 0.0, 0.07]     # 70 mm: through the block and the sag below it (circle)
  shaft_radius: 0.0015       # [m]

occlusion:
  samples_per_side: 16       # occlusion disk sampled s x s (paper: 16 x 16)

solver:
  integrator: implicit       # implicit (backward Euler, a step a frame) | explicit (substeps)
