"""The paper's two-step filter (section 3.3) for pairing expressions across faces.

Step 1 keeps the ``k`` candidates (the paper: 30) whose emotion probabilities are closest to
the query's by Jensen–Shannon divergence; step 2 picks, among those, the one nearest in the
geometric features (L2). Emotion first, geometry second: a combined single distance lets a
geometrically close face with the wrong emotion win (the paper's argument).
"""

from __future__ import annotations

import numpy as np

__all__ = ["js_divergence", "two_step_match", "combined_match"]

_EPS = 1e-12


def js_divergence(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Jensen–Shannon divergence (natural log) between distributions along the last axis;
    broadcasts (e.g. one query against N candidates)."""
    p = np.clip(np.asarray(p, dtype=np.float64), _EPS, None)
    q = np.clip(np.asarray(q, dtype=np.float64), _EPS, None)
    p = p / p.sum(-1, keepdims=True)
    q = q / q.sum(-1, keepdims=True)
    m = (p + q) / 2
    return 0.5 * np.sum(p * np.log(p / m), -1) + 0.5 * np.sum(q * np.log(q / m), -1)


def two_step_match(
    query_probs: np.ndarray,
    query_geo: np.ndarray,
    cand_probs: np.ndarray,
    cand_geo: np.ndarray,
    k: int = 30,
) -> np.ndarray:
    """For each query (Q × C probabilities, Q × F features), the index of its match among
    N candidates. Ties in step 1 are broken by candidate index (stable), in step 2 likewise.
    """
    qp, qg = np.atleast_2d(query_probs), np.atleast_2d(query_geo)
    k = min(k, len(cand_probs))
    out = np.empty(len(qp), dtype=np.int64)
    for i, (p, g) in enumerate(zip(qp, qg, strict=True)):
        js = js_divergence(p[None], cand_probs)
        top = np.argsort(js, kind="stable")[:k]
        d = np.linalg.norm(cand_geo[top] - g, axis=1)
        out[i] = top[int(np.argmin(d))]
    return out


def combined_match(
    query_probs: np.ndarray,
    query_geo: np.ndarray,
    cand_probs: np.ndarray,
    cand_geo: np.ndarray,
    weight: float = 1.0,
) -> np.ndarray:
    """The one-step alternative: argmin of JS + ``weight`` × L2 (for the comparison table)."""
    qp, qg = np.atleast_2d(query_probs), np.atleast_2d(query_geo)
    out = np.empty(len(qp), dtype=np.int64)
    for i, (p, g) in enumerate(zip(qp, qg, strict=True)):
        score = js_divergence(p[None], cand_probs) + weight * np.linalg.norm(cand_geo - g, axis=1)
        out[i] = int(np.argmin(score))
    return out
