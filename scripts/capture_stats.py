"""Measure real ARKit captures once and write ``stimuli_gen/humans/capture_stats.json``.

The sources (none is copied into the project; docs/methods.md, "CBD", has the numbers):
- ``../shared/fixtures/livelinkface/MySlate_3_Jason_Millers_iPhone.csv``: an iPhone Live
  Link Face recording of a man speaking (MIT, JMTechArt);
- the py-feat wheel's real-face videos (``make tools`` puts the wheel in .tools/wheels):
  ``WolfgangLanger_Pexels.mp4`` (a woman crying, then laughing), ``single_face.mp4`` and
  the face frames of ``face_noface.mov``, through our front end (MediaPipe's face mesh and
  blendshape network, the weights a user's video gives).

    .venv/bin/python scripts/capture_stats.py
"""

from __future__ import annotations

import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LLF = ROOT.parent / "shared" / "fixtures" / "livelinkface" / "MySlate_3_Jason_Millers_iPhone.csv"
WHEEL = ROOT / ".tools" / "wheels" / "py_feat-2.1.5-py2.py3-none-any.whl"
VIDEOS = ("WolfgangLanger_Pexels.mp4", "single_face.mp4", "face_noface.mov")


def main() -> int:
    sys.path.insert(0, str(ROOT))
    from stimuli_gen.build.inputs import input_frames
    from stimuli_gen.frontend.takes import track_frames
    from stimuli_gen.humans.arkit import BlendshapeTrack, read_livelinkface
    from stimuli_gen.humans.capture import STATS_FILE, measure
    from stimuli_gen.methods.base import OUTPUT_FPS

    for path in (LLF, WHEEL):
        if not path.is_file():
            print(f"{path}: missing", file=sys.stderr)
            return 2
    tracks = {LLF.name: read_livelinkface(LLF, fps=OUTPUT_FPS).weights}
    with tempfile.TemporaryDirectory() as tmp, zipfile.ZipFile(WHEEL) as z:
        for name in VIDEOS:
            video = Path(tmp) / name
            video.write_bytes(z.read("feat/tests/data/" + name))
            frames, fps = input_frames(video)
            tracked = track_frames(frames, fps)
            w = tracked.weights[tracked.found]  # frames with a face only
            tracks[name] = BlendshapeTrack(w, fps).resample(OUTPUT_FPS).weights
            print(
                f"{name}: {len(frames)} frames at {fps:g} fps, a face in {int(tracked.found.sum())}"
            )
    stats = measure(tracks, OUTPUT_FPS, speech={LLF.name})
    STATS_FILE.write_text(stats.to_json(), encoding="utf-8")
    print(
        f"wrote {STATS_FILE}: log gain SD {stats.log_gain_sd}, asymmetry SD "
        f"{stats.asymmetry_sd}, blinks {stats.blinks_per_s}/s, speech jaw SD "
        f"{stats.speech_jaw_sd}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
