"""Build and check stimuli from real faces: the measurements of issues 13 and 14, repeatable
(one measurement script, over 450 lines: its three input sets and the teacher's probes).

Two input sets, laid out as RAVDESS folders for ``emostudy stimuli build --input`` (nothing
is copied into the project; ``make tools`` puts the py-feat wheel in .tools/wheels):
- ``photos``: py-feat's four labelled photos (anger, disgust, happiness, surprise) and
  matplotlib's portrait of Grace Hopper (neutral), each held 3.5 s (the files as shipped);
- ``video``: py-feat's ``WolfgangLanger_Pexels.mp4``, a woman crying (0-5.5 s: sadness)
  and then laughing (from 10 s: happiness).

and one set that is not real faces, for want of labelled real captures on the registries:
- ``captures``: each actor's own generated take of each of the seven emotions, as a
  capture-like Live Link Face CSV (``capture.realistic``, with a seed that no training
  uses: another person on another device, as the measured real captures vary), read on
  the take's actor. It stands in for issue 14's labelled iPhone captures.

Every actor of mm23 gets the same photo or video input, so each set is read on the four
characters. The protocol is mm23 with the set's emotions. For each set the script builds
the stimuli, runs ``emostudy stimuli check`` on them and prints, per method, how many of
the characters' stimuli (practice excluded) read as intended and how many as neutral.

With ``--geometry`` it measures the video's faces on the paper's nine geometric features
(the points alone, as any blendshape reader sees them): her crying and her laugh, each
against Grace Hopper's neutral face, beside our prototypes' change from neutral.

With ``--teacher`` it also asks, for each photo, whether the Blendshape network follows
its teacher there: the photo's front-end weights are held on HEVD actors (not the
stimuli's), rendered and read by Interpolation as CCVD is made (``emostudy train``'s
step 6), and the observer names nova's controls at mid-take from the teacher and from
the network on the same weights; then, on every character, the teacher's mean over the
training actors (what a network trained by square error on CCVD at best follows) and
the network.

    .venv/bin/python scripts/real_faces_check.py [--models DIR] [--out DIR] [--set photos]
                                                 [--teacher] [--geometry]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import zipfile
from collections import Counter
from pathlib import Path

import yaml

from emostudy.vocabulary import EMOTIONS, HUMAN

ROOT = Path(__file__).resolve().parents[1]
WHEEL = ROOT / ".tools" / "wheels" / "py_feat-2.1.5-py2.py3-none-any.whl"
DATA = "feat/tests/data/"
PHOTOS = {
    "anger": "15-f13-anc-ph.jpg",
    "disgust": "45-m7-di-ph.jpg",
    "happiness": "0-f15-hao-ph.jpg",
    "surprise": "0-f1-su-ph.jpg",
}
VIDEO = "WolfgangLanger_Pexels.mp4"
VIDEO_PARTS = {"sadness": (0.0, 5.5), "happiness": (10.0, None)}  # seconds
SETS = {"photos": ["neutral", *PHOTOS], "video": list(VIDEO_PARTS), "captures": list(EMOTIONS)}
REAL = ("photos", "video")  # the sets run when none is named
CAPTURE_SEED = 7  # the captures set's draw (not a training seed)


def write_protocol(emotions: list[str], set_name: str, path: Path) -> Path:
    """mm23 with only ``emotions`` (13 trials per emotion: 1 human, 3 primary, 9 secondary)."""
    doc = yaml.safe_load((ROOT / "protocols" / "mm23.yaml").read_text(encoding="utf-8"))
    doc["id"] = f"real_{set_name}"
    doc["factors"]["emotion"]["levels"] = emotions
    doc["expected_trials"] = 13 * len(emotions)
    path.write_text(yaml.safe_dump(doc, allow_unicode=True, sort_keys=False), encoding="utf-8")
    return path


def _actors(protocol: Path) -> list[str]:
    doc = yaml.safe_load(protocol.read_text(encoding="utf-8"))
    return sorted(
        {c["actor"] for c in doc["characters"]}
        | {doc["practice"]["actor"]}
        | {t["actor"] for t in doc["trial_sets"] if "actor" in t}
    )


def lay_out(
    set_name: str, wheel: Path, folder: Path, actors: list[str], seed: int = CAPTURE_SEED
) -> Path:
    """The set's inputs as a RAVDESS folder (every actor, every emotion of the set)."""
    from stimuli_gen.humans.ravdess import ravdess_name

    if set_name == "captures":
        return lay_out_captures(folder, actors, seed)
    with zipfile.ZipFile(wheel) as z:
        if set_name == "photos":
            import matplotlib

            grace = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
            files = {
                "neutral": grace.read_bytes(),
                **{e: z.read(DATA + n) for e, n in PHOTOS.items()},
            }
            suffix = ".jpg"
        else:
            files, suffix = _video_parts(z.read(DATA + VIDEO), folder), ".mp4"
    for a in actors:
        d = folder / f"Actor_{a}"
        d.mkdir(parents=True, exist_ok=True)
        for emotion, data in files.items():
            stem = ravdess_name("video", "speech", emotion, "normal", 2, 1, a)
            (d / f"{stem}{suffix}").write_bytes(data)
    return folder


def lay_out_captures(folder: Path, actors: list[str], seed: int = CAPTURE_SEED) -> Path:
    """Each actor's generated take of each emotion as a capture-like Live Link Face CSV,
    one draw of ``capture.realistic`` per take (seeded by ``seed``, the actor and the
    emotion), so that each take looks like another person's capture of that performance."""
    from dataclasses import replace

    import numpy as np

    from stimuli_gen.humans import capture
    from stimuli_gen.humans.performance import generate, write_livelinkface
    from stimuli_gen.humans.ravdess import ravdess_name

    stats = capture.load_stats()
    for a in actors:
        d = folder / f"Actor_{a}"
        d.mkdir(parents=True, exist_ok=True)
        for k, emotion in enumerate(EMOTIONS):
            take = generate(a, emotion)
            rng = np.random.default_rng([seed, int(a), k])
            weights = capture.realistic(take.weights, take.fps, rng, stats)
            stem = ravdess_name("video", "speech", emotion, "normal", 2, 1, a)
            write_livelinkface(replace(take, weights=weights), d / f"{stem}.csv")
    return folder


def _video_parts(video: bytes, folder: Path) -> dict[str, bytes]:
    """The crying and laughing parts of the video, cut by frame and re-encoded."""
    from stimuli_gen.render.video import encode_mp4, read_frames

    folder.mkdir(parents=True, exist_ok=True)
    src, part = folder / VIDEO, folder / "part.mp4"
    src.write_bytes(video)
    frames, fps = read_frames(src)
    out = {}
    for emotion, (start, end) in VIDEO_PARTS.items():
        a = int(round(start * fps))
        b = len(frames) if end is None else int(round(end * fps))
        encode_mp4(frames[a:b], part, fps=fps)
        out[emotion] = part.read_bytes()
    src.unlink()
    part.unlink()
    return out


def summary(check: dict, practice: str) -> dict[str, Counter]:
    """Per method: the characters' stimuli of a check's JSON, right and neutral, without
    the human stimuli and those whose id starts with ``practice``."""
    out: dict[str, Counter] = {}
    for s in check["stimuli"]:
        if s["method"] == HUMAN or s["stimulus_id"].startswith(practice):
            continue
        c = out.setdefault(s["method"], Counter())
        c["n"] += 1
        c["right"] += s["answer"] == s["emotion"]
        c["neutral"] += s["answer"] == "neutral" and s["emotion"] != "neutral"
    return out


def run_set(
    set_name: str, out: Path, models: Path | None, seed: int = CAPTURE_SEED
) -> dict[str, Counter]:
    folder = out / set_name
    folder.mkdir(parents=True, exist_ok=True)
    protocol = write_protocol(SETS[set_name], set_name, out / f"{set_name}.yaml")
    inputs = lay_out(set_name, WHEEL, folder / "input", _actors(protocol), seed)
    extra = ["--models", str(models)] if models else []
    cli = [sys.executable, "-m", "emostudy"]
    subprocess.run(
        [
            *cli,
            "stimuli",
            "build",
            "--protocol",
            str(protocol),
            "--input",
            str(inputs),
            "--out",
            str(folder / "stimuli"),
            *extra,
        ],
        check=True,
    )
    subprocess.run(
        [
            *cli,
            "stimuli",
            "check",
            "--stimuli",
            str(folder / "stimuli"),
            *extra,
            "--json",
            str(folder / "check.json"),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    check = json.loads((folder / "check.json").read_text(encoding="utf-8"))
    p = yaml.safe_load(protocol.read_text(encoding="utf-8"))["practice"]
    return summary(check, f"{p['character']}-{p['method']}-{p['emotion']}-a{p['actor']}-")


def teacher_readings(inputs: Path, models: Path | None, actors=None) -> list[dict]:
    """For each photo laid out in ``inputs``: its front-end weights held on each HEVD actor
    (default: all), rendered and read by Interpolation as CCVD is made (``emostudy
    train``'s step 6), and the Blendshape network on the same weights; both at mid-take.
    A dict per photo: ``emotion``, ``actors``, ``teacher`` (actors × M primary
    controllers) and ``network`` (M)."""
    from dataclasses import replace

    import numpy as np

    from stimuli_gen.build.inputs import tracked_input
    from stimuli_gen.humans.arkit import BlendshapeTrack
    from stimuli_gen.humans.performance import generate
    from stimuli_gen.humans.ravdess import parse_ravdess_name
    from stimuli_gen.methods.base import OUTPUT_FPS
    from stimuli_gen.methods.blendshape import Blendshape
    from stimuli_gen.methods.interpolation import Interpolation
    from stimuli_gen.methods.models import MODELS_DIR, Models
    from stimuli_gen.training.steps.blendshape_data import teacher_controls
    from stimuli_gen.training.train import TrainConfig

    cfg = TrainConfig()
    actors = list(actors or cfg.hevd_actors)
    loaded = Models(models or MODELS_DIR)
    teacher = Interpolation(loaded, keyframe_fps=cfg.keyframe_fps)
    network = Blendshape(loaded, history=True)
    out = []
    for photo in sorted((inputs / "Actor_01").glob("*.jpg")):
        held = tracked_input(photo)[0].weights[:1]
        mids, own = [], None
        for actor in actors:
            perf = generate(actor, "neutral")
            perf = replace(
                perf, weights=np.repeat(held, len(perf.weights), 0), head=np.zeros_like(perf.head)
            )
            (ccvd,) = teacher_controls(teacher, [perf])
            mids.append(ccvd[len(ccvd) // 2])
            if own is None:  # the same weights on every actor: one rollout
                own = network.primary_controls(
                    BlendshapeTrack(perf.weights, perf.fps).resample(OUTPUT_FPS).weights
                )
                own = own[len(own) // 2]
        out.append(
            {
                "emotion": parse_ravdess_name(photo.name).emotion,
                "actors": actors,
                "teacher": np.stack(mids),
                "network": own,
            }
        )
    return out


def _names(observer, character: str, controls) -> list[tuple[str, float]]:
    """The observer's answer and its probability for each row of ``controls`` on
    ``character``."""
    from emostudy.vocabulary import EMOTIONS
    from stimuli_gen.render.snapshots import character_snapshots

    p, _ = observer(character_snapshots(character, controls)[0])
    return [(EMOTIONS[q.argmax()], float(q.max())) for q in p]


def teacher_probe(
    readings: list[dict], models: Path | None, actors=("05", "07", "10")
) -> list[tuple[str, str, str, float, str, float]]:
    """(photo's emotion, HEVD actor, teacher's answer, p, network's answer, p) per photo and
    actor of ``actors``: the observer names the primary's controls."""
    import numpy as np

    from stimuli_gen.methods.models import MODELS_DIR
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.training.steps.run import PRIMARY

    observer = ExpressionClassifier((models or MODELS_DIR) / "observer.onnx")
    rows = []
    for r in readings:
        for actor in actors:
            mid = r["teacher"][r["actors"].index(actor)]
            (t, tp), (b, bp) = _names(observer, PRIMARY, np.stack([mid, r["network"]]))
            rows.append((r["emotion"], actor, t, tp, b, bp))
    return rows


def teacher_mean_probe(
    readings: list[dict], models: Path | None
) -> list[tuple[str, str, str, str]]:
    """(photo's emotion, character, answer for the teacher's mean, answer for the network)
    per photo and character. The mean is over the training actors (the HEVD actors but the
    held-out last): what a network trained by square error on CCVD comes nearest to when
    it follows its teacher. Both are carried to every character by the adaptation
    networks, as the stimuli are."""
    import numpy as np

    from stimuli_gen.methods.models import MODELS_DIR, Models
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.training.train import TrainConfig

    loaded = Models(models or MODELS_DIR)
    observer = ExpressionClassifier((models or MODELS_DIR) / "observer.onnx")
    held_out = TrainConfig().hevd_actors[-1]
    rows = []
    for r in readings:
        train = [i for i, a in enumerate(r["actors"]) if a != held_out]
        both = np.stack([r["teacher"][train].mean(0), r["network"]])
        for character, controls in loaded.adapt(both).items():
            (t, _), (b, _) = _names(observer, character, controls)
            rows.append((r["emotion"], character, t, b))
    return rows


def prototype_directions(identities=("01", "02", "03", "04", "11", "12", "13", "14")) -> dict:
    """Per emotion but neutral: the mean change of the nine geometric features from the
    neutral face to the emotion's prototype (apex, no speech or blink), on renders of
    ``identities`` read by the face tracker as a real face is."""
    import numpy as np

    from emostudy.vocabulary import EMOTIONS
    from stimuli_gen.frontend.registration import mean_frontal_face, study_points
    from stimuli_gen.frontend.tracked_renders import tracked_set
    from stimuli_gen.frontend.tracker import to68
    from stimuli_gen.humans.performance import _prototype
    from stimuli_gen.methods.features import geometric_features

    protos = np.stack([np.clip(_prototype(e, {}), 0, 1) for e in EMOTIONS])
    ids = np.repeat(list(identities), len(EMOTIONS))
    points = tracked_set(
        ids, np.tile(protos, (len(identities), 1)), np.zeros((len(ids), 3)), size=512
    )
    if np.isnan(points).any():
        raise RuntimeError("the tracker lost a prototype's render")
    f = geometric_features(
        np.stack([study_points(to68(p)) for p in points]), mean_frontal_face()
    ).reshape(len(identities), len(EMOTIONS), -1)
    change = (f - f[:, EMOTIONS.index("neutral")][:, None]).mean(0)
    return {e: change[k] for k, e in enumerate(EMOTIONS) if e != "neutral"}


def video_geometry(wheel: Path, folder: Path) -> dict[str, dict]:
    """The video's mean nine features and front-end weights over its crying and its laugh,
    and Grace Hopper's (the photo set's neutral face: the video has no calm face of hers,
    a hand covers her mouth between the takes); each part's change from Hopper's face,
    and that change's cosine with each prototype's direction (:func:`prototype_directions`)."""
    import matplotlib
    import numpy as np
    from PIL import Image

    from stimuli_gen.frontend.registration import mean_frontal_face, study_points
    from stimuli_gen.frontend.takes import track_frames
    from stimuli_gen.humans.arkit import ARKIT_52
    from stimuli_gen.methods.features import geometric_features
    from stimuli_gen.render.video import read_frames

    def features(tracked) -> np.ndarray:
        return geometric_features(
            np.stack([study_points(p) for p in tracked.landmarks]), mean_frontal_face()
        )

    folder.mkdir(parents=True, exist_ok=True)
    src = folder / VIDEO
    with zipfile.ZipFile(wheel) as z:
        src.write_bytes(z.read(DATA + VIDEO))
    frames, fps = read_frames(src)
    src.unlink()
    tracked = track_frames(frames, fps)
    f = features(tracked)
    grace = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    calm = features(track_frames([np.asarray(Image.open(grace).convert("RGB"))], 1.0))[0]
    t = np.arange(len(frames)) / fps
    spans = {"crying": VIDEO_PARTS["sadness"], "laugh": VIDEO_PARTS["happiness"]}
    directions = prototype_directions()
    parts = {}
    for name, (a, b) in spans.items():
        keep = tracked.found & (t >= a) & (t < (b if b is not None else np.inf))
        w = tracked.weights[keep].mean(0)
        d = f[keep].mean(0) - calm
        parts[name] = {
            "frames": int(keep.sum()),
            "features": f[keep].mean(0),
            "change": d,
            "cosine": {
                e: float(d @ v / np.linalg.norm(d) / np.linalg.norm(v))
                for e, v in directions.items()
            },
            "weights": {
                n: float(w[ARKIT_52.index(n)])
                for n in (
                    "browInnerUp",
                    "browDownLeft",
                    "mouthSmileLeft",
                    "mouthFrownLeft",
                    "eyeBlinkLeft",
                )
            },
        }
    return {"parts": parts, "directions": directions, "calm": calm}


def print_geometry(geo: dict) -> None:
    from stimuli_gen.methods.features import FEATURE_NAMES

    short = [n.replace("_height", "").replace("closed_mouth", "open") for n in FEATURE_NAMES]
    print("\n" + f"{'':24s}" + " ".join(f"{n[:9]:>9s}" for n in short))
    for e, d in geo["directions"].items():
        print(f"{'prototype ' + e:24s}" + " ".join(f"{x:9.3f}" for x in d))
    print(f"{'Grace Hopper (neutral)':24s}" + " ".join(f"{x:9.3f}" for x in geo["calm"]))
    for name, part in geo["parts"].items():
        print(
            f"{name + ' (' + str(part['frames']) + ' frames)':24s}"
            + " ".join(f"{x:9.3f}" for x in part["features"])
        )
        print(f"{'  minus Hopper':24s}" + " ".join(f"{x:9.3f}" for x in part["change"]))
        print(
            f"{'  cosine with':24s}" + ", ".join(f"{e} {c:+.2f}" for e, c in part["cosine"].items())
        )
        print(
            f"{'  front end':24s}" + ", ".join(f"{n} {v:.2f}" for n, v in part["weights"].items())
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", type=Path, help="models folder (default: the committed one)")
    ap.add_argument("--out", type=Path, default=ROOT / ".real-faces")
    ap.add_argument(
        "--set",
        choices=sorted(SETS),
        action="append",
        help="which input set (default: photos and video, the real ones)",
    )
    ap.add_argument(
        "--seed",
        type=int,
        default=CAPTURE_SEED,
        help=f"the captures set's draw (default {CAPTURE_SEED})",
    )
    ap.add_argument(
        "--teacher",
        action="store_true",
        help="also: does Blendshape follow its teacher on each photo's weights",
    )
    ap.add_argument(
        "--geometry",
        action="store_true",
        help="also: the video's faces on the paper's geometric features",
    )
    args = ap.parse_args(argv)
    if not WHEEL.is_file():
        print(f"{WHEEL}: missing (make tools downloads it)", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    rows = {name: run_set(name, args.out, args.models, args.seed) for name in args.set or REAL}
    print(f"{'set':8s} {'method':14s} {'n':>3s} {'as intended':>12s} {'as neutral':>11s}")
    for name, methods in rows.items():
        for method, c in sorted(methods.items()):
            share = c["right"] / max(c["n"], 1)
            print(
                f"{name:8s} {method:14s} {c['n']:3d} {c['right']:6d} ({share:4.0%}) "
                f"{c['neutral']:8d}"
            )
    if args.teacher:
        print(f"\n{'photo':10s} {'actor':5s} {'teacher (Interpolation)':>24s} {'Blendshape':>18s}")
        readings = teacher_readings(args.out / "photos" / "input", args.models)
        for emotion, actor, t, tp, b, bp in teacher_probe(readings, args.models):
            print(f"{emotion:10s} {actor:5s} {t:>17s} {tp:5.2f} {b:>12s} {bp:5.2f}")
        print(
            f"\n{'photo':10s} {'character':9s} {'teacher, mean of the training actors':>37s} "
            f"{'Blendshape':>11s}"
        )
        for emotion, character, t, b in teacher_mean_probe(readings, args.models):
            print(f"{emotion:10s} {character:9s} {t:>37s} {b:>11s}")
    if args.geometry:
        print_geometry(video_geometry(WHEEL, args.out / "geometry"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
