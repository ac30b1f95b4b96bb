"""The stimulus set: what the build reads (``inputs``), ``stimuli build`` (``builder``), the
set's objective metrics, its animation curves and their export, and the perceiving bots'
observer.

The names below load their module on first use (``emostudy.lazy``).
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "check": ["check_stimuli", "summary_rows", "confusion", "write_check_json", "CHECK_SCHEMA"],
        "builder": ["BuildSettings", "build_stimuli", "apex_frame", "GENERATOR"],
        "curves": ["Curves", "read_curves", "write_curves", "CurvesError"],
        "export": ["export_animation", "FORMATS"],
        "inputs": [
            "RecordingError",
            "INPUT_KINDS",
            "STILL_SECONDS",
            "find_recordings",
            "read_take",
            "input_frames",
            "tracked_input",
        ],
        "metrics": ["stimulus_metrics", "write_metrics_markdown", "PAPER_ADAPTATION_L2"],
        "perception": [
            "observe",
            "observe_inputs",
            "stimulus_frames",
            "Readings",
            "PerceivingPolicy",
            "make_policy",
            "Traits",
        ],
    },
)
