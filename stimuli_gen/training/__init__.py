"""``emostudy train``: the databases and every network of the two solutions, from seeds
(PyTorch for the CNN, numpy for the MLPs; both exported to ONNX).

The names below load their module on first use (``emostudy.lazy``).
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "character": ["train_character", "CHARACTER", "SMALL_CHARACTER"],
        "classifier": [
            "build_network",
            "train_classifier",
            "train_observer",
            "export_onnx",
            "torch_outputs",
            "fit",
            "EMBEDDING",
        ],
        "databases": ["ExpressionDB", "ced3d", "ced2d", "pose_controllers"],
        "matching": ["js_divergence", "two_step_match", "combined_match"],
        "mlp": ["MLP"],
        "realface": ["BASE_MODEL", "OnnxNet", "finetune", "export_onnx"],
        "train": ["TrainConfig", "train", "SMALL"],
    },
)
