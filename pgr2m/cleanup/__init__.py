"""Motion clean-up: planted feet, a real floor, no jitter (the stage between the decoder and the animator).

* :mod:`pgr2m.cleanup.stage` — ``cleanup_motion``, its ``CleanupConfig`` and ``CleanupReport``
* :mod:`pgr2m.cleanup.legs` — which joints are hip, knee, ankle and toe
* :mod:`pgr2m.cleanup.contacts` — foot contacts from height, speed and the model's contact channels
* :mod:`pgr2m.cleanup.foot_lock` — held feet, legs by two-bone IK, the body lowered where legs cannot reach
* :mod:`pgr2m.cleanup.smoothing` — jitter low-pass and rigid bone lengths
"""

from pgr2m.cleanup.stage import CleanupConfig, CleanupReport, CleanupResult, cleanup_motion

__all__ = ["CleanupConfig", "CleanupReport", "CleanupResult", "cleanup_motion",
           "stage", "legs", "contacts", "foot_lock", "smoothing"]
