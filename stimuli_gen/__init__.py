"""The stimulus generator: human performances → the methods → rendered stimuli + manifest.

Sub-packages by concern, in the order the data flows:

- :mod:`stimuli_gen.characters` — the characters and actors: meshes, rigs, faces, glTF;
- :mod:`stimuli_gen.humans` — human performances, ARKit weights and their file readers;
- :mod:`stimuli_gen.frontend` — real faces in: tracker, blendshape network, ``live``;
- :mod:`stimuli_gen.methods` — baseline, Interpolation and Blendshape behind one interface;
- :mod:`stimuli_gen.training` — ``emostudy train``: the databases and networks;
- :mod:`stimuli_gen.render` — the renderer, video files, snapshots, sheets, test cards;
- :mod:`stimuli_gen.build` — ``stimuli build``, its inputs, its metrics, the observer bots.

``stimuli_gen/models`` holds the trained networks (ONNX). Importing this package loads
nothing; each sub-package loads a module when one of its names is first used.
"""
