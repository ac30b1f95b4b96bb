"""The methods that drive characters from a human face, behind one interface (``Method``:
``start``/``step`` for a stream, ``run`` for a take), and the trained networks they run
(ONNX in onnxruntime, ``stimuli_gen/models``).

The names below load their module on first use (``emostudy.lazy``).
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "base": [
            "Take",
            "Frame",
            "Method",
            "METHOD_CLASSES",
            "OUTPUT_FPS",
            "output_frames",
            "make_method",
            "available_methods",
        ],
        "baseline": ["CorrespondenceMap", "Baseline"],
        "blendshape": ["Blendshape"],
        "features": ["FEATURE_NAMES", "register_affine", "geometric_features", "FeatureSpace"],
        "interpolation": ["Interpolation"],
        "models": ["Models", "MODELS_DIR"],
        "networks": ["OnnxModel", "ExpressionClassifier"],
    },
)
