"""Real faces in: MediaPipe's detector and face mesh (ONNX, ``models/``), the blendshape
regressor, registration to the study frame, tracked takes, and ``emostudy live``.

The names below load their module on first use (``emostudy.lazy``).
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "live": ["LivePipeline", "LiveStats", "frame_source", "serve", "run_live"],
    "registration": ["STUDY_SIZE", "mean_frontal_face", "definition_offset", "registration",
        "register", "study_points"],
    "regressor": ["ArkitRegressor", "face_features", "neutral_reference", "train_regressor",
        "REGRESSOR_FILE", "NEUTRAL_FRAMES"],
    "samples": ["real_face", "real_face_clip"],
    "takes": ["Tracked", "track_frames", "tracked_take", "kept", "HOLD_S", "FADE_S"],
    "tracker": ["Detection", "Face", "FaceTracker", "MESH_TO_68", "TRACKER_DIR", "to68", "warp"],
})
