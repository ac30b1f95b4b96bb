"""The lab-session app: runs a protocol's sessions and stores every response durably.

``create_app`` (:mod:`study_app.app`) is the application factory, as in Flask's tutorial:
it loads the protocol, opens the stimulus manifest and the database and registers one
blueprint per concern. It is loaded on first use, so ``import study_app`` is cheap.
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {"app": ["create_app", "StudyState"]})
