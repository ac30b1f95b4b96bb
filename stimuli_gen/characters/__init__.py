"""The stylized characters and the human actors' heads: meshes, rigs, faces, glTF, the
triangles the study camera sees, the 68 landmarks, the built assets (``assets/``), and the
characters users import into a library of theirs.

The names below load their module on first use (``emostudy.lazy``).
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "assets_io": ["build_assets", "character", "actor", "BUILT"],
        "catalog": [
            "ASSETS",
            "Character",
            "Actor",
            "character_specs",
            "expressions",
            "build_character",
            "load_actor",
            "shape_pose",
            "solve_pose",
            "face_params",
            "prototype_weights",
            "CHARACTER_IDS",
            "ACTOR_IDS",
        ],
        "face": ["FaceParams", "build_face", "SHAPES", "JOINTS"],
        "gltf": ["load_glb", "GltfError", "GltfDocument"],
        "gltf_write": ["save_glb", "Bone", "skin_of"],
        "importer": ["import_character", "ImportReport"],
        "import_poses": ["CharacterImportError"],
        "library": ["use_library", "find_character", "load_library_character"],
        "names": ["arkit_name", "emotion_name"],
        "scene": ["Scene", "read_scene"],
        "standard_gltf": ["arkit_head", "save_standard_glb"],
        "landmarks": ["landmark_vertices", "SUBSET_49"],
        "mesh": ["Joint", "Mesh", "ellipsoid", "merge", "vertex_normals", "rotation"],
        "rig": ["Controller", "Driver", "Corrective", "Rig", "RigError"],
        "visibility": ["Visibility", "find_visible", "load_visibility", "save_visibility"],
    },
)
