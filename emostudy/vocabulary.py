"""The study's words, declared once: every part and every contract takes them from here
(the protocol module re-exports them). Plain tuples, so that reading them loads nothing."""

__all__ = ["EMOTIONS", "RESPONSES", "METHODS", "ROLES", "MEDIA_KINDS", "HUMAN"]

EMOTIONS = ("neutral", "anger", "sadness", "fear", "disgust", "happiness", "surprise")
RESPONSES = (*EMOTIONS, "other")
HUMAN = "human"                      # the method and character of the actors' own recordings
METHODS = (HUMAN, "baseline", "interpolation", "blendshape")
ROLES = (HUMAN, "primary", "secondary")
MEDIA_KINDS = ("image", "video")
