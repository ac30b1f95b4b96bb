"""emostudy: perceptual studies of facial animation on stylized 3D characters.

The package holds what the parts share: the protocol model (:mod:`emostudy.protocol`), the
raw trial CSV and stimulus manifest contracts (:mod:`emostudy.rawcsv`,
:mod:`emostudy.manifest`) and the one ``emostudy`` command (:mod:`emostudy.cli`).
"""

__version__ = "0.1.0"
