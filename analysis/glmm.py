"""Binomial generalized linear mixed models by the Laplace approximation, as lme4's glmer.

``glmm_binomial`` fits ``logit P(y = 1) = X β + Σ_g Z_g b_g`` with independent random
intercepts ``b_g ~ N(0, σ²_g)`` for one or more grouping factors, nested or crossed
(participants × stimuli in the report). As glmer (``nAGQ = 1``, its default):

- the random effects are ``b = Λ u`` with ``Λ = diag(θ_g)`` and ``u ~ N(0, I)``;
- for given (θ, β), penalized iteratively reweighted least squares finds the conditional
  mode ``u*`` of ``Σ log p(y | η) − ½‖u‖²``;
- the Laplace deviance is ``−2 Σ log p(y | η*) + ‖u*‖² + log det(ΛᵀZᵀWZΛ + I)``;
- θ is first optimised with β profiled in the same PIRLS (glmer's ``nAGQ = 0`` stage), then
  θ and β together on the Laplace deviance;
- the Wald standard errors of β are glmer's default (``use.hessian = TRUE``): the β block
  of twice the inverse Hessian of the deviance over (θ, β), by lme4's central differences
  (steps of 1e-4) over the deviance *as glmer's stage-2 function evaluates it*
  (``se="glmer"``): PIRLS over u from the stage-1 linear predictor, stopped at
  ``tolPwrss = 1e-7``, the log-determinant taken at the weights of the step before the
  last. That function is smooth but a little off the exact Laplace deviance, and its
  curvature is what glmer prints. z = β / SE, two-sided normal p.

  On lme4's cbpp this gives 0.2313, 0.3032, 0.3229, 0.4221 against glmer's printed 0.2312,
  0.3032, 0.3228, 0.4220. The same Hessian with PIRLS converged at every point
  (``se="exact"``) gives 0.2325, 0.3066, 0.3266, 0.4274, as the ``glmm`` package prints;
  ``se="rx"`` is lme4's ``RX`` route (θ treated as known), which glmer also falls back to
  when its Hessian is not usable.

``loglik`` is ``−deviance / 2`` for the rows as given (one Bernoulli row per trial); glmer's
log-likelihood of the same rows aggregated into binomial counts differs by the binomial
coefficients. ``aic = −2 loglik + 2 (p + number of variance components)``.

Fixed factors use treatment contrasts with the first level as the reference; terms are named
as R names them (``period2``). Checked against lme4 on its ``cbpp`` data
(``tests/analysis/test_glmm.py``).

The report's model of recognition, built on this fit, is ``analysis/recognition.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis._design import DesignError

__all__ = ["GlmmResult", "glmm_binomial"]

_PIRLS_STEP = 1e-11  # PIRLS ends when no Newton step moves u or β more than this
_PIRLS_MAX = 200
_HESSIAN_STEP = 1e-3  # central differences of the converged deviance (se="exact")
_GLMER_STEP = 1e-4  # lme4's deriv12
_GLMER_TOL_PWRSS = 1e-7  # glmerControl(tolPwrss)


@dataclass
class GlmmResult:
    """A fitted binomial GLMM: the tables of glmer's ``summary()``, tidy."""

    fixed: pd.DataFrame  # term, estimate, se, z, p
    random: pd.DataFrame  # group, variance, sd, levels
    vcov: np.ndarray  # of the fixed effects, in ``fixed``'s order
    loglik: float
    aic: float
    n: int
    deviance: float
    converged: bool
    method: str = "laplace"
    se_route: str = "glmer"  # which route gave the SEs (``glmm_binomial``'s ``se``)

    def to_json(self) -> dict:
        """The contract of ``emostudy glmm --json`` (docs/analysis.md)."""
        return {
            "method": self.method,
            "fixed": [
                {
                    "term": r["term"],
                    "estimate": float(r["estimate"]),
                    "se": float(r["se"]),
                    "z": float(r["z"]),
                    "p": float(r["p"]),
                }
                for r in self.fixed.to_dict("records")
            ],
            "random": [
                {"group": r["group"], "variance": float(r["variance"])}
                for r in self.random.to_dict("records")
            ],
            "loglik": float(self.loglik),
            "aic": float(self.aic),
            "n": int(self.n),
        }


def _levels(col: pd.Series) -> list:
    """A factor's levels in R's order: categorical order, else sorted (numbers as numbers)."""
    if isinstance(col.dtype, pd.CategoricalDtype):
        return [lv for lv in col.cat.categories if lv in set(col)]
    values = col.unique().tolist()
    try:
        return sorted(values, key=float)
    except (TypeError, ValueError):
        return sorted(values, key=str)


def _model_matrices(
    data: pd.DataFrame, dv: str, fixed: Sequence[str], groups: Sequence[str], levels: dict | None
):
    """y, X (intercept + treatment dummies), the term names, and per group its codes and
    level count."""
    missing = [c for c in (dv, *fixed, *groups) if c not in data.columns]
    if missing:
        raise DesignError(f"missing column(s) {missing}; the data have {list(data.columns)}")
    if not groups:
        raise DesignError("give at least one grouping factor (--groups)")
    empty = [c for c in (dv, *fixed, *groups) if data[c].isna().any()]
    if empty:
        rows = np.flatnonzero(data[empty[0]].isna().to_numpy())[:5] + 2
        raise DesignError(f"column '{empty[0]}' is empty in row(s) {rows.tolist()}")
    y = pd.to_numeric(data[dv], errors="coerce").to_numpy(dtype=float)
    bad = ~np.isin(y, (0.0, 1.0))
    if bad.any():
        rows = (np.flatnonzero(bad)[:5] + 2).tolist()
        raise DesignError(
            f"column '{dv}' must be 0 or 1 (one Bernoulli trial per row); row(s) {rows} are not"
        )
    columns, names = [np.ones(len(data))], ["(Intercept)"]
    for f in fixed:
        lv = list((levels or {}).get(f) or _levels(data[f]))
        if len(lv) < 2:
            raise DesignError(f"fixed factor '{f}' needs at least 2 levels, has {lv}")
        values = data[f].to_numpy()
        for level in lv:
            seen = y[values == level]
            if len(seen) and (seen == seen[0]).all():
                # Complete separation: that level's log-odds run off to ±∞ (glmer would warn
                # and print an estimate of the optimiser's choosing).
                raise DesignError(
                    f"'{dv}' is {seen[0]:g} in all {len(seen)} rows of {f} = "
                    f"{level}: its effect is not estimable (complete "
                    "separation)"
                )
        for level in lv[1:]:
            columns.append((values == level).astype(float))
            names.append(f"{f}{level}")
    X = np.column_stack(columns)
    if np.linalg.matrix_rank(X) < X.shape[1]:
        raise DesignError(
            f"the fixed effects {list(fixed)} are not estimable from these "
            "rows (a level never occurs, or two factors coincide)"
        )
    coded = []
    for g in groups:
        codes, uniques = pd.factorize(data[g], sort=True)
        coded.append((codes, len(uniques)))
    return y, X, names, coded


class _Laplace:
    """The Laplace deviance of one data set as a function of (θ, β), with PIRLS inside."""

    def __init__(self, y: np.ndarray, X: np.ndarray, coded: list[tuple[np.ndarray, int]]):
        from scipy import sparse

        self.y, self.X = y, X
        self.sizes = [q for _, q in coded]
        offsets = np.cumsum([0, *self.sizes])
        n = len(y)
        rows = np.concatenate([np.arange(n)] * len(coded))
        cols = np.concatenate([codes + offsets[k] for k, (codes, _) in enumerate(coded)])
        self.Z = sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, int(offsets[-1])))
        self.u = np.zeros(self.Z.shape[1])

    def lam(self, theta: np.ndarray) -> np.ndarray:
        return np.repeat(theta, self.sizes)

    def _pirls(self, theta: np.ndarray, beta: np.ndarray | None):
        """The conditional mode u* (and β too when ``beta`` is None) and the pieces of the
        deviance there: (u, β, η, the Cholesky factor of ΛᵀZᵀWZΛ + I)."""
        lam = self.lam(theta)
        ZL = self.Z.multiply(lam[None, :]).tocsr()
        X, y = self.X, self.y
        p = X.shape[1]
        joint = beta is None
        u = self.u.copy()
        b = np.zeros(p) if joint else np.asarray(beta, dtype=float)
        eta = X @ b + ZL @ u
        obj = _loglik_terms(y, eta).sum() - 0.5 * u @ u
        for _ in range(_PIRLS_MAX):
            mu = _expit(eta)
            w = mu * (1 - mu)
            ZtW = ZL.T.multiply(w[None, :]).tocsr()
            A = (ZtW @ ZL).toarray() + np.eye(len(u))
            g_u = ZL.T @ (y - mu) - u
            if joint:
                B = np.asarray(ZtW @ X)
                C = X.T @ (w[:, None] * X)
                H = np.block([[A, B], [B.T, C]])
                g = np.r_[g_u, X.T @ (y - mu)]
            else:
                H, g = A, g_u
            step = np.linalg.solve(H, g)
            done = np.abs(step).max() < _PIRLS_STEP
            for _half in range(30):  # step halving keeps the objective rising
                u_new = u + step[: len(u)]
                b_new = b + step[len(u) :] if joint else b
                eta_new = X @ b_new + ZL @ u_new
                obj_new = _loglik_terms(y, eta_new).sum() - 0.5 * u_new @ u_new
                if obj_new >= obj - 1e-12 * abs(obj):
                    break
                step = step / 2
            u, b, eta, obj = u_new, b_new, eta_new, obj_new
            if done:
                break
        mu = _expit(eta)
        w = mu * (1 - mu)
        A = (ZL.T.multiply(w[None, :]).tocsr() @ ZL).toarray() + np.eye(len(u))
        self.u = u
        return u, b, eta, np.linalg.cholesky(A), ZL, w

    def deviance(self, theta: np.ndarray, beta: np.ndarray | None = None) -> float:
        u, _, eta, L, _, _ = self._pirls(np.abs(theta), beta)
        return float(-2 * _loglik_terms(self.y, eta).sum() + u @ u + 2 * np.log(np.diag(L)).sum())

    def glmer_deviance(
        self, theta: np.ndarray, beta: np.ndarray, eta0: np.ndarray, tol: float = _GLMER_TOL_PWRSS
    ) -> float:
        """The Laplace deviance as glmer's stage-2 deviance function evaluates it (lme4's
        ``pwrssUpdate``): PIRLS over u alone, from the stage-1 linear predictor ``eta0``
        each time, until the penalized deviance changes by less than ``tol`` (relative);
        the log-determinant is that of the weights the last step started from. Near the
        optimum that is two steps, so the value is a smooth function a little off the
        exact one, and its Hessian is the one glmer's SEs come from."""
        lam = self.lam(theta)
        ZL = self.Z.multiply(lam[None, :]).tocsr()
        y, offset = self.y, self.X @ beta
        eta, old, old_u = eta0.copy(), np.inf, None
        for _ in range(_PIRLS_MAX):
            mu = _expit(eta)
            w = mu * (1 - mu)
            A = (ZL.T.multiply(w[None, :]).tocsr() @ ZL).toarray() + np.eye(ZL.shape[1])
            L = np.linalg.cholesky(A)
            u = np.linalg.solve(A, ZL.T @ (w * (eta - offset) + (y - mu)))
            pdev = -2 * _loglik_terms(y, offset + ZL @ u).sum() + u @ u
            for _half in range(10):  # lme4's step halving toward the last u
                if old_u is None or pdev <= old:
                    break
                u = (u + old_u) / 2
                pdev = -2 * _loglik_terms(y, offset + ZL @ u).sum() + u @ u
            eta = offset + ZL @ u
            if abs((old - pdev) / pdev) < tol:
                break
            old, old_u = pdev, u
        return float(pdev + 2 * np.log(np.diag(L)).sum())

    def vcov_glmer(self, theta: np.ndarray, beta: np.ndarray, eta0: np.ndarray) -> np.ndarray:
        """glmer's SEs (``use.hessian = TRUE``): the β block of 2 H⁻¹, H the Hessian of
        :meth:`glmer_deviance` over (θ, β) by lme4's ``deriv12`` (steps of 1e-4)."""
        k = len(theta)
        H = _central_hessian(
            lambda v: self.glmer_deviance(v[:k], v[k:], eta0), np.r_[theta, beta], _GLMER_STEP
        )
        return 2 * np.linalg.inv(H)[k:, k:]

    def vcov_exact(self, theta: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """The β block of 2 H⁻¹, H the Hessian of the Laplace deviance over (θ, β), with
        PIRLS run to convergence at every point."""
        k = len(theta)
        v0 = np.r_[theta, beta]
        H = _central_hessian(
            lambda v: self.deviance(v[:k], v[k:]), v0, _HESSIAN_STEP * np.maximum(1.0, np.abs(v0))
        )
        self._pirls(theta, beta)  # leave u at the optimum
        return 2 * np.linalg.inv(H)[k:, k:]

    def vcov_rx(self, theta: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """The β block of the inverse joint penalized Hessian of (u, β) at the mode (lme4's
        ``RX``, ``use.hessian = FALSE``: it treats θ as known)."""
        _, _, _, L, ZL, w = self._pirls(theta, beta)
        X = self.X
        B = np.asarray(ZL.T.multiply(w[None, :]).tocsr() @ X)
        C = X.T @ (w[:, None] * X)
        S = np.linalg.solve(L, B)  # L⁻¹ B, so Bᵀ A⁻¹ B = Sᵀ S
        return np.linalg.inv(C - S.T @ S)


def _expit(eta: np.ndarray) -> np.ndarray:
    return 0.5 * (1 + np.tanh(0.5 * eta))  # stable for large |η|


def _loglik_terms(y: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """log p(y | η) per Bernoulli row: y η − log(1 + e^η)."""
    return y * eta - np.logaddexp(0.0, eta)


def _central_hessian(f, x: np.ndarray, step) -> np.ndarray:
    """The Hessian of ``f`` at ``x`` by central differences (lme4's ``deriv12`` scheme)."""
    n = len(x)
    h = np.broadcast_to(np.asarray(step, dtype=float), (n,))
    cache: dict = {}

    def at(*moves) -> float:
        key = tuple(sorted(moves))
        if key not in cache:
            v = x.copy()
            for i, s in moves:
                v[i] += s * h[i]
            cache[key] = f(v)
        return cache[key]

    H = np.empty((n, n))
    for i in range(n):
        H[i, i] = (at((i, 1)) - 2 * at() + at((i, -1))) / h[i] ** 2
        for j in range(i):
            H[i, j] = H[j, i] = (
                at((i, 1), (j, 1))
                - at((i, 1), (j, -1))
                - at((i, -1), (j, 1))
                + at((i, -1), (j, -1))
            ) / (4 * h[i] * h[j])
    return H


def _optimise(model: _Laplace, k: int):
    """glmer's two stages (see the module docstring); returns the stage-2 result and the
    stage-1 linear predictor (where glmer's stage-2 PIRLS starts)."""
    from scipy import optimize

    # Stage 1 (glmer's nAGQ = 0): θ alone, β found with u in PIRLS.
    stage1 = optimize.minimize(
        lambda th: model.deviance(th, None), np.ones(k), method="L-BFGS-B", bounds=[(0, None)] * k
    )
    theta0 = np.abs(stage1.x)
    _, beta0, eta0, *_ = model._pirls(theta0, None)
    # Stage 2: θ and β together on the Laplace deviance.
    bounds = [(0, None)] * k + [(None, None)] * len(beta0)
    stage2 = optimize.minimize(
        lambda v: model.deviance(v[:k], v[k:]),
        np.r_[theta0, beta0],
        method="L-BFGS-B",
        bounds=bounds,
        options={"ftol": 1e-15, "gtol": 1e-9, "maxiter": 500},
    )
    return stage2, eta0


SE_ROUTES = ("glmer", "exact", "rx")


def _covariance(
    model: _Laplace, se: str, theta: np.ndarray, beta: np.ndarray, eta0: np.ndarray
) -> tuple[np.ndarray, str]:
    """The fixed effects' covariance by the chosen route, and the route taken. The glmer
    route falls back to RX, as glmer's ``vcov`` does, when the covariance is not positive
    definite, and when a variance is within a step (1e-4) of 0. At 0 glmer's Hessian is
    not defined and it falls back too; just above 0 its ``deriv12`` takes one-sided steps,
    which are not reproduced here."""
    if se == "rx":
        return model.vcov_rx(theta, beta), "rx"
    if se == "exact":
        return model.vcov_exact(theta, beta), "exact"
    if np.all(theta >= _GLMER_STEP):
        vcov = model.vcov_glmer(theta, beta, eta0)
        if np.all(np.isfinite(vcov)) and np.linalg.eigvalsh(vcov).min() > 0:
            return vcov, "glmer"
    return model.vcov_rx(theta, beta), "rx (glmer's fallback: its Hessian is not usable here)"


def glmm_binomial(
    data: pd.DataFrame,
    dv: str,
    fixed: Sequence[str],
    groups: Sequence[str],
    levels: dict | None = None,
    se: str = "glmer",
) -> GlmmResult:
    """Fit the binomial GLMM (see the module docstring) to one 0/1 row per trial.

    ``fixed``: factor columns (treatment contrasts, first level the reference; ``levels``
    may give a factor's level order); ``groups``: the grouping columns, each with a random
    intercept; ``se``: the Wald SEs' route, ``glmer`` (its default, as glmer computes
    it), ``exact`` (the same Hessian with PIRLS converged) or ``rx`` (θ treated as known).
    Raises :class:`analysis.DesignError` on unusable data.
    """
    if se not in SE_ROUTES:
        raise ValueError(f"se must be one of {SE_ROUTES}, got {se!r}")
    from scipy import stats

    fixed, groups = list(fixed), list(groups)
    y, X, names, coded = _model_matrices(data, dv, fixed, groups, levels)
    model = _Laplace(y, X, coded)
    k = len(groups)
    try:
        stage2, eta0 = _optimise(model, k)
        theta, beta = np.abs(stage2.x[:k]), stage2.x[k:]
        dev = model.deviance(theta, beta)
        vcov, route = _covariance(model, se, theta, beta, eta0)
    except np.linalg.LinAlgError as exc:
        raise DesignError(
            f"the model could not be fitted ({exc}): the outcome is (nearly) "
            "separated by the fixed effects, or the design is degenerate"
        ) from None
    if not np.all(np.isfinite(vcov)) or np.any(np.diag(vcov) <= 0):
        raise DesignError(
            "the model's standard errors are not defined at its optimum (the "
            "deviance is flat or not convex there: too few trials per level?)"
        )
    sd = np.sqrt(np.diag(vcov))
    z = beta / sd
    fixed_tab = pd.DataFrame(
        {"term": names, "estimate": beta, "se": sd, "z": z, "p": 2 * stats.norm.sf(np.abs(z))}
    )
    random_tab = pd.DataFrame(
        {"group": groups, "variance": theta**2, "sd": theta, "levels": [q for _, q in coded]}
    )
    loglik = -dev / 2
    return GlmmResult(
        fixed_tab,
        random_tab,
        vcov,
        loglik,
        -2 * loglik + 2 * (len(beta) + k),
        len(y),
        dev,
        bool(stage2.success),
        se_route=route,
    )
