"""Pictures: the headless renderer (moderngl on EGL), video and PNG files, the classifier's
snapshots, contact sheets and the test cards.

The names below load their module on first use (``emostudy.lazy``).
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "cards": ["build_cards", "card_frames"],
        "renderer": ["Camera", "Renderer", "look_at", "perspective", "shared_renderer"],
        "sheet": ["character_sheet", "actor_sheet", "stimulus_sheet"],
        "snapshots": [
            "INPUT_SIZE",
            "classifier_input",
            "face_input",
            "face_inputs",
            "classifier_points",
            "human_snapshots",
            "character_snapshots",
        ],
        "video": [
            "encode_mp4",
            "read_frames",
            "read_frames_at",
            "video_info",
            "write_png",
            "write_y4m",
        ],
    },
)
