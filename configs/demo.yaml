# `make demo`: the built-in example clip (vidfluid synth demo/clip --kind waves --preset demo,
# 96x72 px, 40 frames at 25 fps, 1 cm per pixel, 10 cm deep) with one wooden crate dropped in.
# Paths are relative to this file.
input:
  path: ../demo/clip/clip.mkv
workdir: ../demo/work
scene:
  meters_per_pixel: 0.01
  bed_depth_m: 0.1
  light_tilt_deg: 30.0     # the light the clip was rendered with; leave both out to estimate it
  light_slant_deg: 45.0
volumize:
  radius_px: 1.0           # 1 cm particles: about 8.6k per frame
  headroom: 2.0            # room above the water for the crate to fall from
simulate:
  scene:
    solids:
      - name: crate
        shape: box
        size: [0.16, 0.12, 0.08]   # m
        center: [0.48, 0.36, 0.19] # m: its bottom 5 cm above the water
        density: 500               # kg/m^3: floats half immersed
mesh:
  render: true
  usd: true                # also demo/work/mesh/scene.usdc: the whole animation in one USD file
