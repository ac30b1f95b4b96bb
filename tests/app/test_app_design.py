"""Trial order and condition choice: seeded, complete, constraint-respecting."""

from __future__ import annotations

from itertools import pairwise

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from study_app.design import choose_condition, participant_seed, trial_order


@given(seed=st.integers(0, 2**48), factor=st.sampled_from([None, "character", "emotion", "method"]))
@settings(max_examples=40, deadline=None)
def test_order_is_a_permutation_without_immediate_repeats(mm23, seed, factor):
    trials = mm23.trials("video")
    order = trial_order(trials, seed, factor)
    assert sorted(t.stimulus_id for t in order) == sorted(t.stimulus_id for t in trials)
    if factor:
        assert all(getattr(a, factor) != getattr(b, factor) for a, b in pairwise(order))
    assert order == trial_order(trials, seed, factor)


def test_orders_differ_between_seeds(mm23):
    trials = mm23.trials("image")
    orders = {tuple(t.stimulus_id for t in trial_order(trials, s)) for s in range(20)}
    assert len(orders) == 20


def test_impossible_constraint_is_an_error(mm23):
    # Only nova trials: every neighbour shares the character.
    trials = [t for t in mm23.trials("video") if t.character == "nova"]
    with pytest.raises(ValueError, match="no immediate repeat of 'character'"):
        trial_order(trials, 1, "character")


def test_choose_condition_takes_the_emptiest_and_breaks_ties_by_seed():
    assert choose_condition(["video", "image"], {"video": 3, "image": 2}, 0) == "image"
    picks = {choose_condition(["video", "image"], {}, participant_seed(1, i)) for i in range(20)}
    assert picks == {"video", "image"}
    assert participant_seed(1, 5) == participant_seed(1, 5) != participant_seed(2, 5)
