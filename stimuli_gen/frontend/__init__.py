"""Real faces in: MediaPipe's detector, face mesh and blendshape network (ONNX,
``models/``), registration to the study frame, tracked takes, and ``emostudy live``.

The names below load their module on first use (``emostudy.lazy``).
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "live": ["LivePipeline", "LiveStats", "frame_source", "run_live"],
        "live_web": ["BrowserFrames", "FrameError", "LatestFrame", "PreviewServer", "serve"],
        "registration": [
            "STUDY_SIZE",
            "mean_frontal_face",
            "definition_offset",
            "registration",
            "register",
            "study_points",
        ],
        "blendshapes": ["FaceBlendshapes", "BLENDSHAPES_FILE", "MESH_SUBSET", "NETWORK_NAMES"],
        "samples": ["real_face", "real_face_clip"],
        "takes": ["Tracked", "track_frames", "tracked_take", "kept", "HOLD_S", "FADE_S"],
        "tracked_renders": ["tracked_set"],
        "tracker": [
            "Detection",
            "Face",
            "FaceTracker",
            "IRIS_CENTRES",
            "MESH_POINTS",
            "MESH_TO_68",
            "TRACKER_DIR",
            "eye_centres",
            "to68",
            "warp",
        ],
    },
)
