# vidfluid configuration: `vidfluid run this.yaml`, or `--config this.yaml` on any
# stage command (which reads its own section). Command-line options override this
# file; this file overrides the built-in defaults shown here. Paths are relative
# to this file's folder.

workdir: work    # folder of the stage files; relative to the config file

input:
  path: clip.mkv    # video file (mp4, avi, mov, mkv) or folder of frames; relative paths are relative to the config file
  frames: null    # frame range A:B (0-based, B exclusive, either may be empty), e.g. '0:100'

scene:
  fps: null    # [1/s] frame rate; default: the container's
  meters_per_pixel: 0.01    # [m/px] scene scale s: world metres per image pixel
  bed_depth_m: 0.1    # [m] still-water depth d from the river bed to the mean surface
  light_tilt_deg: null    # [deg] light tilt, from +x (columns) toward +y (rows); default: estimated from the frames
  light_slant_deg: null    # [deg] light slant from the viewing axis; default: estimated from the frames
  albedo: null    # surface albedo in grey levels / 255; default: estimated

reconstruct:
  method: fourier    # shape-from-shading method
  iterations: 5    # tsai-shah: Newton iterations per frame
  wn: 0.0001    # tsai-shah: Wn regulariser
  outlier_k: 30    # statistical outlier removal: neighbours k
  outlier_std: 2.0    # outlier threshold: mean + this many standard deviations
  fill_window: 3    # hole-filling window (odd), px
  smooth_window: 3    # box smoothing window (odd; 1 = off), px

velocity:
  method: momentum    # continuity: the paper's energy (eq. 7); momentum: adds the shallow-water momentum equation
  alpha: 1.0    # smoothness weight alpha
  tol: 1.0e-06    # relative residual of the solver
  maxiter: 1000    # solver iteration cap per frame

volumize:
  radius_px: null    # [px] particle radius R (spacing 2R); default: chosen for a sensible particle count
  max_particles: 300000    # target particle count per frame when radius_px is not set
  smoothing: true    # smooth particle velocities with the paper's kernel

simulate:
  kernel: muller2003    # SPH kernel set
  boundary: akinci2012    # box boundary: boundary particles, or the paper's spring-damper
  smoothing_length: 2.0    # kernel support h in particle spacings (paper: 1)
  cfl: 0.4    # CFL number lambda
  dt_max: 0.001    # [s] upper bound of the adaptive time step (paper: fixed 1 ms)
  sound_speed: null    # [m/s] speed of sound; default: 10 x the largest expected speed
  viscosity: 0.01    # [Pa s] dynamic viscosity mu
  artificial_viscosity: 0.1    # Monaghan alpha: adds alpha rho0 c (h/2) / 10 to the viscosity (numerical damping WCSPH needs)
  wall_viscosity: 0.0    # [Pa s] friction of the box walls and solids' boundary particles (0: free slip)
  adaptive_dt: true    # CFL-adaptive step capped at dt_max; false: the paper's fixed step dt_max
  max_density_ratio: 1.5    # blow-up detection: stop when a density exceeds this many rho0
  correction: true    # correct the fluid toward the video every frame
  correct:
    match_radius: 1.0    # pair an SPH and a video particle closer than this, in particle radii R
    drop_radius: 3.0    # unmatched SPH particles closer than this to the video data are dropped, farther ones kept as splash, in radii R
    icp_max_iterations: 30    # ICP iteration cap per frame
    icp_tolerance: 1.0e-06    # ICP stops when the update is below this (rad and radii)
    min_matched_fraction: 0.3    # skip a frame's correction when fewer of the video particles match
  beta: 0.5    # direct forcing: share of the tangential relative velocity kept at a fluid-solid contact
  frames: null    # video-frame intervals to simulate; default: all
  scene: {}    # solids, see docs/contract.md 'Scene'

mesh:
  cell_radii: 0.5    # grid cell of the surface field, in particle radii
  render: true    # render PNG frames and render.mp4
