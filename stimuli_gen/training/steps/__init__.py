"""The steps of ``emostudy train``, one module each, in the order they run (paper sections
3–4; our choices in docs/methods.md):

1. :mod:`.human_set` — HED: labelled human expressions of generated identities, rendered.
2. :mod:`.character_sets` — CED-3D and CED-2D per character: labelled controller vectors,
   their renders, landmarks and features.
3. :mod:`.classifiers` — the expression classifier (HED, fine-tuned on CED-2D: it reads
   the characters); the human-face classifiers (the real-face network fine-tuned on HED:
   they read humans); the geometric feature spaces.
4. :mod:`.transfer` — human → primary pairs by the two-step filter; the 3D expression
   transfer network (eq. 2, and MSE, which solution 1 uses).
5. :mod:`.adaptation` — primary → secondary pairs; one adaptation MLP per secondary.
6. :mod:`.blendshape_data` and :mod:`.blendshape_net` — HEVD performances of other actors:
   CBD (their ARKit weights, clean, capture-like and as the front end reads them) and CCVD
   (solution 1's controllers for the same frames); the blendshape adaptation network
   (trained on its own rollouts too) and its frame-by-frame variant.
7. :mod:`.observer` — an observer classifier for ``stimuli check``/``metrics``: another
   seed, other samples, characters only, never used to make stimuli.

Each step reads what earlier steps returned and writes its files and metrics through a
:class:`~.run.Run`. ``emostudy train --character`` (``training/character.py``) runs steps
2, 3a, 5 and 7 for one imported character with the same functions.
"""
