# eyesky pipeline configuration: every key, with its default.
# A file given to `eyesky run --config FILE` only needs the keys it changes.

tracker:                 # first-version IoU tracker (eyesky/tracking/iou.py)
  iou_threshold: 0.3     # min IoU between a track's last box and a detection; the paper uses
                         #   0.3 for fast drone motion
  max_age: 15            # frames a track survives without a matching detection
  min_hits: 3            # matched frames before a track is reported
  min_score: 0.1         # detections scoring below this are ignored

localizer:               # Det+Flat_Ground_Asmp (eyesky/frontend/flatground.py)
  ground_height: 0.0     # height of the flat ground in the world frame [m] (z = 0 at take-off)
  max_range: 500.0       # footpoints whose ray meets the ground farther than this [m] get no 3D
  min_depression_deg: 1.0  # rays less than this below the horizon get no 3D estimate

output:
  summary_every: 30      # frames between rewrites of summary.json during a run
