"""Perceiving bots look at the stimulus: clear faces are recognised, neutral ones are not."""

from __future__ import annotations

import io
import random

import numpy as np
import pytest
from PIL import Image

from emostudy.protocol import EMOTIONS
from stimuli_gen.build.perception import PerceivingPolicy, Traits
from stimuli_gen.characters.assets_io import character
from stimuli_gen.render.renderer import Renderer
from study_app.bots import TrialView, load_policy

OPTIONS = {
    "response_expression": (*EMOTIONS, "other"),
    "intensity": tuple(str(v) for v in range(1, 8)),
    "appeal": tuple(str(v) for v in range(1, 8)),
}


def _png(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


@pytest.fixture(scope="module")
def stills():
    r = Renderer(256)
    out = {}
    for cid in ("nova", "kip"):
        ch = character(cid)
        out[cid] = {
            e: _png(r.render(ch.pose(ch.key_poses[e]), ch.mesh.colors, ch.mesh.faces))
            for e in EMOTIONS
        }
    return out


def _recognition(policy, stimuli: dict[str, bytes], seed: int) -> tuple[float, list[int]]:
    """Share of answers that name the intended emotion, over 8 participants."""
    hits, n, intensities = 0, 0, []
    view = TrialView(1, 1, False, "image", 256, 256, OPTIONS)
    for p in range(8):
        bot = policy.participant(seed + p)
        rng = random.Random(p)
        for intended, data in stimuli.items():
            ans = bot.answer(view, data, rng)
            assert set(ans) == {*OPTIONS, "rt_ms"} and ans["rt_ms"] > 0
            assert ans["response_expression"] in OPTIONS["response_expression"]
            intensities.append(int(ans["intensity"]))
            hits += ans["response_expression"] == intended
            n += 1
    return hits / n, intensities


def test_answers_follow_the_stimulus(stills):
    policy = load_policy("perceiving")
    assert isinstance(policy, PerceivingPolicy)
    for cid, by_emotion in stills.items():
        clear, clear_int = _recognition(policy, by_emotion, 10)
        # The same trials with every stimulus replaced by the neutral face.
        neutral_only, neutral_int = _recognition(
            policy, {e: by_emotion["neutral"] for e in by_emotion}, 10
        )
        assert clear > 0.6, cid
        assert neutral_only < 0.3, cid  # only the "neutral" trial can be a hit
        assert np.mean(clear_int) > np.mean(neutral_int) + 1, cid


def test_participants_differ_but_a_seed_repeats(stills):
    policy = load_policy("perceiving")
    a, b = policy.participant(1), policy.participant(2)
    assert a.traits != b.traits and policy.participant(1).traits == a.traits
    view = TrialView(1, 1, False, "image", 256, 256, OPTIONS)
    data = stills["nova"]["happiness"]
    first = [a.answer(view, data, random.Random(5)) for _ in range(3)]
    again = [policy.participant(1).answer(view, data, random.Random(5)) for _ in range(3)]
    assert first == again


def test_video_is_decoded_and_judged(tmp_path):
    from stimuli_gen.render.video import encode_mp4

    ch = character("nova")
    r = Renderer(128, samples=0)
    neutral = ch.pose(ch.key_poses["neutral"])
    happy = ch.pose(ch.key_poses["happiness"])
    frames = np.stack(
        [
            r.render(neutral + (happy - neutral) * min(1.0, k / 6), ch.mesh.colors, ch.mesh.faces)
            for k in range(12)
        ]
    )
    encode_mp4(frames, tmp_path / "clip.mp4")
    policy = PerceivingPolicy(traits=Traits(1.0, 0.0, 0.0, 0.0, 0.0))
    probs = policy.perceive((tmp_path / "clip.mp4").read_bytes(), "video")
    assert probs.shape == (7,) and EMOTIONS[int(np.argmax(probs))] == "happiness"


def test_the_bots_of_a_run_share_the_observers_readings(stills):
    """Each stimulus is judged once per run, whatever the number of bots and threads; the
    shared reading is the observer's own; each bot still answers from its own traits."""
    from concurrent.futures import ThreadPoolExecutor

    from stimuli_gen.build.perception import observe

    policy = PerceivingPolicy()
    calls = []
    real = policy.observer

    def counting(images):
        calls.append(len(images))
        return real(images)

    policy.readings.observer = counting
    bots = [policy.participant(seed) for seed in range(6)]
    data = list(stills["nova"].values())
    view = TrialView(1, 1, False, "image", 256, 256, OPTIONS)

    def take(k: int) -> list[dict]:
        rng = random.Random(k)
        return [bots[k].answer(view, d, rng) for d in data]

    with ThreadPoolExecutor(max_workers=6) as pool:
        answers = list(pool.map(take, range(6)))
    assert len(calls) == len(data) == policy.readings.judged
    assert policy.readings.reused == 5 * len(data)
    fresh = observe(real, np.asarray(Image.open(io.BytesIO(data[3])).convert("RGB"))[None])
    np.testing.assert_array_equal(bots[2].perceive(data[3], "image"), fresh)
    # The same readings, other traits and draws: not every participant answers alike.
    assert len({tuple(a["intensity"] for a in per_bot) for per_bot in answers}) > 1
    assert "judged 7 distinct stimuli" in policy.summary()
