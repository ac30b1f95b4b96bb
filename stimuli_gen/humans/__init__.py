"""Human performances: ARKit-52 weights and their file readers (Live Link Face, MediaPipe,
plain CSVs), generated performances and recordings, RAVDESS names, the generated identities.

The names below load their module on first use (``emostudy.lazy``).
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "arkit": [
            "ARKIT_52",
            "BlendshapeTrack",
            "BlendshapeFileError",
            "read_livelinkface",
            "read_mediapipe_pbtxt",
            "read_blendshape_csv",
            "read_blendshapes",
            "canonical_name",
        ],
        "identities": [
            "HED_IDENTITIES",
            "HEVD_ACTORS",
            "identity",
            "HumanSet",
            "hed_samples",
            "expression_weights",
        ],
        "performance": [
            "Performance",
            "generate",
            "add_syllable",
            "INTENSITY",
            "SYLLABLES",
            "write_livelinkface",
        ],
        "ravdess": [
            "RavdessName",
            "RavdessNameError",
            "parse_ravdess_name",
            "ravdess_name",
            "scan_ravdess",
            "EMOTION_CODES",
            "PAPER_SELECTION",
        ],
        "recordings": ["render_performance", "write_ravdess"],
    },
)
