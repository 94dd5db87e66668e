# eyesky pipeline configuration: every key, with its default.
# A file given to `eyesky run --config FILE` only needs the keys it changes.

frontend:                # images -> camera motion and ground planes (eyesky/frontend/)
  vo:                    # semi-direct visual odometry (vo.py): relative poses for the estimator
    enabled: true        # run it (false: the estimator bridges frames with telemetry alone)
    pyramid_levels: 5    # image pyramid levels built (0 = full resolution)
    align_max_level: 4   # sparse image alignment starts at this (coarsest) level ...
    align_min_level: 1   # ... and stops at this one (SVO stops at level 2 on 752x480)
    align_max_iter: 30   # Gauss-Newton iterations per level
    patch_size: 4        # square patch side for the photometric error [px]
    huber_k: 1.345       # Huber threshold in robust sigma (MAD) of the photometric residual
    align_velocity_sigma: 0.005   # motion prior: sigma of the translation's change per frame [m]
    refine_velocity_sigma: 0.005  # the same prior in pose refinement [m per px]
    max_features: 250    # map points and depth seeds kept at most
    grid_cell: 32        # one new corner per free grid cell of this size [px]
    fast_threshold: 12   # FAST corner threshold [grey levels]
    lk_window: 15        # Lucas-Kanade window side [px]
    lk_levels: 2         # LK pyramid levels for feature alignment
    lk_max_shift: 4.0    # feature alignment may move a feature this far from its prediction [px]
    reproj_outlier_px: 3.0  # map points further than this after pose refinement are dropped [px]
    refine_iter: 8       # pose refinement Gauss-Newton iterations
    px_sigma: 1.0        # pixel noise for covariances and depth filters [px]
    cov_inflation: 0.15  # covariances x this: LK is ~0.2 px on the simulated flights (calibrated)
    min_tracked: 25      # fewer inliers than this: tracking lost
    max_photometric: 40.0  # mean |residual| above this [grey levels]: tracking lost
    kf_translation_ratio: 0.08  # new keyframe after moving this fraction of the median depth
    kf_min_tracked: 120  # ... or when fewer map points than this are tracked
    seed_convergence: 200.0  # a depth seed converges when sigma_rho < rho_range / this (SVO)
    seed_max_age: 60     # frames a seed may live without converging
    init_min_parallax_deg: 2.3  # median corner shift / focal length to attempt the two-view init [deg]
    init_min_inliers: 60  # essential-matrix inliers the init needs
    init_max_frames: 150  # restart the initialisation after this many frames (forward flight
                         #   over far ground needs ~95 for the parallax)
    init_max_rotation_dev_deg: 3.0  # the two-view rotation must agree with the attitude's [deg]
    scale_window: 8      # keyframes in the barometric scale check
    scale_tolerance: 0.005  # rescale when their median scale ratio is off by more
    scale_gain: 0.0      # fraction of the scale error corrected at once (0: off; over raised
                         #   terrain the map's ground is not the barometer's zero)
  ground:                # ground planes under the objects from multi-view depth (ground.py):
                         #   a GroundObservation per ground cell
    enabled: true        # run it (needs vo.enabled; false: the take-off ground only)
    window: 30           # frames kept for the multi-view depth (the paper's N)
    offsets: [6, 12, 18, 24, 30]  # earlier frames (this many back) each depth is searched in
    every: 5             # estimate the planes every this many frames (depth is the costly part)
    grid: [3, 6]         # rows, columns of pixels sampled in each box's ground patch
    min_patch_px: 4.0    # ground patches thinner than this are skipped [px]
    cell_m: 12.0         # ground cell (region) side [m]: one plane per cell
    map_points: false    # planes also from the VO's map points over the whole image (boxes masked; too sparse yet)
    ray_cast: true       # a box's cell from its ray cast onto the fitted planes, not only z = 0
    ransac_threshold: 0.1  # plane inlier distance [m], at least ...
    ransac_rel_threshold: 0.005  # ... this fraction of the points' median depth
    max_rel_sigma: 0.04  # depths with sigma_d / d above this are not used
    max_height_dev_rel: 0.15  # planes standing off the take-off ground by more than
    max_height_dev_m: 2.0     #   rel * max(camera z, horizontal distance) + m are rejected
    ransac_iters: 150    # RANSAC hypotheses per plane
    min_points: 25       # 3D points a cell needs for a plane
    min_extent_m: 2.0    # the inliers must spread this far in both directions [m]
    max_tilt_deg: 35.0   # planes steeper than this (w.r.t. up) are rejected [deg]
    max_range: 120.0     # footpoints further than this from the camera are ignored [m]
    sigma_normal_floor: 0.02  # normal noise floor [rad]: the fit's own sigma is ~5x too small
    sigma_height_floor: 0.3   # height noise floor [m]: with VO poses plane heights are off by
                              #   0.2-0.8 m, and a too-confident height drags the camera along
                              #   a slope (benchmarks/frontend.py)
    seed: 0              # RANSAC random seed
    depth:               # the multi-view depth of the ground patches (depth.py)
      patch: 7           # ZNCC patch side [px]
      n_samples: 64      # inverse-depth samples along the epipolar segment
      depth_min: 2.0     # depth search range: nearest [m] ...
      depth_max: 150.0   # ... and farthest [m]
      zncc_min: 0.7      # a measurement needs at least this ZNCC score
      min_texture: 2.0   # reference patches with a grey-level std below this are untextured
      min_parallax_px: 3.0  # frames whose epipolar search segment is shorter are skipped [px]
      px_sigma: 1.0      # pixel noise of a measurement along the epipolar line [px]
      converge_ratio: 50.0  # a depth is accepted when sigma_rho < rho_range / this ...
      min_measurements: 2   # ... and at least this many frames measured it
      propagation_passes: 2  # PatchMatch-style passes trying the neighbours' depths
    semidense:           # semi-dense ground depth over the whole image (ground.py, paper
                         #   Sec. 3.3): ZNCC on a sparse pixel grid, object boxes masked out,
                         #   so cells far from the boxes and the drone get planes too
      enabled: false     # off: see issue 11's notes for the measured effect
      every: 10          # search depth every this many frames (amortises the cost)
      grid: [16, 24]     # rows (even in distance along the ground), columns of pixels
      offsets: [15, 30, 45, 60, 90]  # earlier frames each depth is searched in (far ground
                                     #   needs metres of baseline; the drones fly ~2 m/s)
      height_band_m: 10.0    # search only where the ray is within +-this of the take-off
                             #   ground (z = 0) [m]: a shorter segment, fewer samples
      box_margin: 0.25   # object boxes grown by this fraction of their size each side
      max_rel_sigma: 0.15  # depths with sigma_d / d above this are not used
      converge_ratio: 10.0 # depth filter converged when sigma_rho < rho_hi / this (the band
                           #   is narrow; max_rel_sigma decides what is kept)
      ransac_rel_threshold: 0.005  # plane inliers within this fraction of the median depth
      min_points: 50     # points a cell with semi-dense points needs (39 tilted a flat cell 3.4 deg)
      neighbours: 0      # a cell short of 2 * min_points also takes the semi-dense points of
                         #   the cells within this many cells (1: a 3-cell local plane)
      keep_frames: 90    # frames a cell keeps its semi-dense points (the terrain is static)
      observe_all: false # true: a plane observation for every cell with a plane; false: only
                         #   cells under this frame's boxes (all planes still steer ray_cast)

tracker:                 # which tracker eyesky run uses, and the IoU tracker (eyesky/tracking/)
  method: tnt            # tnt: the TrackletNet Tracker (eyesky/tracking/tnt.py, settings under
                         #   tnt: below); iou: the first-version IoU tracker (iou.py, these keys)
  iou_threshold: 0.3     # min IoU between a track's predicted box and a detection; the paper
                         #   uses 0.3 for fast drone motion
  max_age: 15            # frames a track survives without a matching detection
  min_hits: 3            # matched frames before a track is reported
  min_score: 0.1         # detections scoring below this are ignored

tnt:                     # the TrackletNet Tracker (paper Sec. 3.1): tracklets -> TrackletNet
                         #   connectivity -> clustering; online over a sliding window
  tracklets:             # stage 1 (tracklets.py): adjacent frames linked, split when in doubt
    iou_threshold: 0.3   # min motion-compensated IoU between adjacent frames (paper)
    ambiguity: 0.1       # a detection whose two best IoUs are closer than this is not linked
    max_hist_distance: 0.45  # ... nor one whose colour histogram differs more (with images)
    min_score: 0.1       # detections scoring below this are ignored
  cluster:               # stage 3 (clustering.py): tracklets joined into tracks
    max_gap: 60          # tracklets further apart than this [frames] are not joined (and
                         #   interpolate fills gaps up to this)
    gate_base: 2.0       # ... nor ones whose motion-compensated boxes are further apart than
    gate_rate: 0.03      #   gate_base + gate_rate * gap box sizes (after carrying either end's
                         #   velocity across the gap)
    p0: 0.5              # TrackletNet probability at which joining two tracklets is cost-neutral
    lam: 0.3             # weight of non-consecutive tracklet pairs in a cluster's cost
    max_passes: 2        # local-search sweeps (merge/split/switch/break) after the chain cover
    max_per_tracklet: 0  # candidate edges per tracklet (0: all)
    search_steps: 1000   # local-search budget: cluster-cost steps per tracklet frame (dense
                         #   MDMT flights converge in 20-150; a flood of boxes stops here)
  min_length: 5          # tracks with fewer detections are dropped
  min_mean_score: 0.3    # ... and tracks whose mean score is lower
  min_confidence: 0.56   # ... and tracks whose confidence is lower: the mean detection score
                         #   shrunk toward 1 by confidence_prior pseudo-detections (a long
                         #   persistent false positive is found out by its mean score)
  confidence_prior: 3.0  # pseudo-detections of score 1 (short tracks: the benefit of the doubt)
  interpolate: true      # fill a track's gaps (missed detections) by interpolation
  low_score: 0.2         # box smoothing (paper Eq. 12): detections scoring below this ...
  smooth_k: 5            # ... take the mean box size of the past k frames
  appearance_weight: 4.0 # cost weight of the colour-histogram distance (with images)
  appearance_ref: 0.3    # histogram distance that is cost-neutral
  world_max_speed: 15.0  # with 3D positions: joins implying a faster object [m/s] are vetoed
  fps: 30.0              # frame rate for the speed veto (eyesky run uses the flight's)
  world_penalty: 20.0    # cost of such a join
  window: 96             # online: frames clustered together ...
  lag: 32                # ... a frame's tracks are final this many frames after it
  step: 16               # ... the window is clustered again every this many frames
  weights: null          # TrackletNet weights (a state_dict .pt); null: the shipped ones

localizer:               # how 3D positions are made from the tracks
  method: joint          # joint: the GTSAM factor graph (eyesky/backend/estimator.py): camera,
                         #   ground planes and objects estimated together over a sliding window;
                         #   flat: the paper's Det+Flat_Ground_Asmp back-projection
                         #   (eyesky/frontend/flatground.py), frame by frame
  ground_height: 0.0     # height of the flat ground in the world frame [m] (z = 0 at take-off)
  max_range: 500.0       # footpoints whose ray meets the ground farther than this [m] get no 3D
  min_depression_deg: 1.0  # rays less than this below the horizon get no 3D estimate

estimator:               # the joint estimator (localizer.method: joint)
  lag_s: 3.0             # sliding window [s]; a frame is written when it leaves the window
  marginalize_every_s: 1.0  # variables older than lag_s leave in batches this often [s] (each
                            #   batch re-eliminates most of the window; 0: at every update)
  keyframe_interval_s: 0.1  # states (camera, objects) every this many seconds, and at every
                            #   ground observation; frames between are interpolated. 0: every frame
  sigma_baro: 0.2        # barometer height noise [m]
  sigma_baro_bias: 0.3   # prior on the barometer bias at the start [m]
  baro_bias_rate: 0.05   # bias random walk [m/sqrt(s)]
  sigma_tilt_deg: 0.5    # logged roll/pitch + gimbal: camera tilt noise [deg]
  sigma_yaw_deg: 5.0     # compass heading noise [deg] per keyframe without yaw_bias (weak:
                         #   compasses lie, by a bias that is then modelled as noise)
  yaw_bias: auto         # the compass's yaw bias as one state for the flight: each keyframe's
                         #   heading is measured about it; auto: from the first VO step on (VO
                         #   + GPS velocity observe it; without VO nothing does); true: always;
                         #   false: never (sigma_yaw_deg per keyframe, no state)
  sigma_yaw_bias_deg: 10.0  # prior on the yaw bias [deg]
  sigma_yaw_white_deg: 1.0  # heading noise about the bias, per keyframe [deg]
  gps_velocity: true     # GPS velocity between keyframes, each fix once (with VO it sees the
                         #   camera's heading, so the yaw bias)
  gps_velocity_sigma: 0.15          # GPS velocity noise east/north [m/s] (Huber-robust)
  gps_velocity_sigma_vertical: 0.3  # ... and up [m/s]
  gps_velocity_span_s: 1.0  # each fix on the motion between the keyframes this far apart about
                            #   it [s]: long against the VO's per-frame noise, centred on the fix
  gps_velocity_accel: 2.0  # the fix is instantaneous, the factor a mean over the keyframe
                           #   interval: noise grows by this [m/s²] times the fix's distance
                           #   from the interval's middle [s]
  gps_velocity_robust_k: 2.0  # Huber threshold on GPS velocity (whitened)
  gps_sigma_horizontal: 2.5  # GPS error east/north [m]; with gps_bias, its slow offset's sigma
  gps_sigma_vertical: 5.0    # GPS error up [m] (the barometer carries height)
  gps_bias: true             # the receiver's offset as a Gauss-Markov state (false: white GPS)
  gps_bias_tau_s: 20.0       # the offset's time constant [s]
  gps_sigma_white_horizontal: 0.5  # each fix's white noise about the offset, east/north [m] (Huber)
  gps_sigma_white_vertical: 1.0    # ... and up [m]
  telemetry_delta_rot: 0.01    # without VO: frame-to-frame attitude change noise [rad]
  telemetry_delta_trans: 0.1   # without VO: frame-to-frame GPS change noise [m]; GPS error
                               #   is slowly varying, so its changes are far better than its values
  telemetry_delta_vertical: 0.3  # ... and of the barometer, whose noise is white [m]
  vo_gate_m: 1.0             # a VO step whose translation differs from the GPS/baro change by
  vo_gate_rel: 0.5           #   more than vo_gate_m + vo_gate_rel * that change [m] ...
  vo_gate_deg: 3.0           # ... or whose rotation differs from the attitude's by this [deg]
                             #   is dropped (a VO that lost itself); telemetry bridges the step
  drone_max_speed: 15.0      # without VO and GPS: how fast the drone may move [m/s]
  drone_max_turn_rate: 1.5   # ... and turn [rad/s]
  footpoint_sigma_px: 2.0    # box bottom-centre noise [px], at least ...
  footpoint_extent: true     # the box's bottom edge images the footprint's near edge, a class
                             #   radius short of the centre (factors/extent_footpoint.py);
                             #   false: the paper's point footpoint
  footprint:                 # footprint radius per class [m]: mean half-extent along the view,
                             #   (2/pi)(L/2 + W/2) for a typical L x W; a 0.25 m disc for people
    pedestrian: 0.25         # a person's feet and shoulders
    people: 0.25             # ... a group member
    bicycle: 0.76            # 1.8 x 0.6 m
    car: 2.0                 # 4.5 x 1.8 m
    van: 2.23                # 5 x 2 m
    truck: 3.02              # 7 x 2.5 m
    tricycle: 1.18           # 2.5 x 1.2 m
    awning_tricycle: 1.18    # 2.5 x 1.2 m
    bus: 4.63                # 12 x 2.55 m
    motor: 0.89              # 2 x 0.8 m
    other: 0.0               # classes not named: a point
  footpoint_sigma_box: 0.1  # ... this fraction of the box height (box bottoms scatter by
                            #   0.05-0.2 heights about the footprint edge, measured)
  footpoint_robust_k: 2.0    # Huber threshold on footpoints (whitened)
  interpolated_boxes: predict  # boxes the tracker filled into a gap: predict (the motion model steps
                             #   through, no footpoint; the per-track smoother) or measure
  on_ground_sigma: 0.1       # how far an object's ground point may be off its ground plane [m]
  object_coupling: one-way   # one-way: objects localised given camera and ground, informing neither; joint: coupled (least squares then shrinks the scene)
  object_smoother: true      # one-way online: each track smoothed outside the iSAM2 window (same answer, far faster); false: object states in the window
  terrain_sigma_tilt_deg: 5.0   # an unmeasured ground cell is level within this [deg] ...
  terrain_sigma_height: 2.0     # ... at the take-off datum within this [m]
  terrain_continuity: false     # each cell continues its neighbours' planes (hurt the plateau flights)
  terrain_continuity_sigma_tilt_deg: 2.0  # neighbouring cells' normals agree within [deg]
  terrain_continuity_sigma_height: 0.3    # a cell's plane carries on to its neighbour within [m]
  terrain_continuity_robust_k: 1.0        # Cauchy threshold [sigma]: a terrace step is allowed
  ground_sigma_normal: 0.02  # default plane-observation normal noise [rad]
  ground_sigma_height: 0.1   # default plane-observation height noise [m]
  ground_robust_k: 2.0       # Huber threshold on plane observations (whitened): a wrong plane
                             #   must not drag the camera along a slope
  ground_max_tilt_deg: 20.0  # plane observations steeper than this are dropped (a bad fit)
  ground_gate_deg: 5.0       # once a region has 3 plane observations, one whose normal is this
  ground_gate_m: 0.5         #   far off the region's estimate [deg], or whose height is more than
  ground_gate_rel: 0.03      #   ground_gate_m + ground_gate_rel * height off [m], is dropped
  gauge_sigma_heading: 0.01  # a ground frame's heading about its normal [rad]: a gauge, pinned
  gauge_sigma_along: 0.1     # ... and its position along the plane [m]: pinned firmly, which
                             #   keeps the system well conditioned and changes nothing observable
  home_ground_sigma_tilt_deg: 0.05  # the take-off ground (region 0): level to this [deg] ...
  home_ground_sigma_height: 0.05    # ... and at the barometer's zero to this [m]. Tight: with
                                    #   no plane observations it is the flat-ground assumption;
                                    #   looser, a metric motion prior shrinks the scene (issue 3)
  birth_velocity_sigma: 5.0  # prior on a new track's speed [m/s] (x5 for vehicles)
  max_link_gap_s: 2.0        # a track's states further apart than this are not linked
  vertical_q: 1.0            # vertical white-acceleration PSD floor [m^2/s^3] (the ground holds height)
  link_gate_m: 2.0           # a detection this far from its track's prediction [m] ...
  link_gate_range: 0.05      # ... or this fraction of its range starts a new object segment
  relinearize_threshold: 0.1   # iSAM2 relinearisation threshold, every variable
  relinearize_skip: 1        # iSAM2: check for relinearisation every N updates
  partial_relinearization: true  # iSAM2: check only the variables an update touched
  factorization: CHOLESKY    # iSAM2 factorisation: CHOLESKY (fast) or QR (robust, slower)
  reuse_factor_slots: true  # iSAM2 reuses the slots of marginalised factors (memory constant
                            #   in flight length; false: the factor list grows ~1 MB/min)
  covariances: true          # write marginal covariances (sigma_* in objects.csv)
  covariance_every_s: 0.5  # marginals computed this often [s] (one joint marginal of a frame's
                           #   objects); frames between reuse each object's latest one

output:                  # the run folder (eyesky/io/outputs.py)
  summary_every: 30      # frames between rewrites of summary.json during a run

detector:                # the detector eyesky run uses on a flight without a detection file, and
                         #   eyesky detect (eyesky/detect/); its weights come from flight.yaml's
                         #   detector: or --detector, not from here
  score_threshold: 0.3   # detections scoring below this after Soft-NMS are dropped
  candidate_threshold: 0.05  # anchors scoring below this are no candidates for Soft-NMS ...
  candidates_per_level: 1000 # ... and at most this many per FPN level, the highest
  nms: gaussian          # gaussian | linear Soft-NMS (Bodla et al. 2017) or hard NMS, per class
  nms_iou: 0.5           # overlap from which linear Soft-NMS and hard NMS act
  nms_sigma: 0.5         # width of Gaussian Soft-NMS: a score is multiplied by exp(-IoU^2 / sigma)
  max_detections: 300    # per frame, the highest scores kept
  track_min_confidence: 0.0  # tnt.min_confidence in a run on this detector's boxes (its scores run lower)

run:                     # how eyesky run spreads its stages over processes (eyesky/workers.py)
  workers: 1             # 1: every stage in turn in one process; 2: VO + ground in a worker
                         #   process; 3: the tracker in a second one; auto: 1 on two cores or
                         #   fewer, else min(3, cores - 1). The outputs are the same whichever
                         #   (eyesky run --workers overrides this)
  queue_frames: 8        # frames in flight at most, read and not yet localised (back-pressure)
