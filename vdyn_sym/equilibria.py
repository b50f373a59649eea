"""Equilibrium curves of the vehicle models by continuation (thesis chapter 4).

:func:`trace_equilibria` finds every equilibrium of a model while one quantity (``delta``, ``u``, ``dF``,
``mu``, ...) is swept and the others are fixed: seeds from a multistart (compiled batched Newton, or
IPOPT) at several sweep values, each seed followed by pseudo-arclength continuation through the folds,
then one batched Newton polish at every grid value of the sweep. Points are classified by the
eigenvalues of A = df/dx with the inputs held at their equilibrium values; folds (saddle-nodes) are
located on the extended system and Hopf points where a complex pair crosses the imaginary axis.

Which quantities are unknown follows from what is fixed: every state and input that is neither fixed
nor swept is an unknown (``mu`` and ``dF`` default to the vehicle's friction and 0), and there must be
exactly as many unknowns as states. For ``bicycle3`` at fixed u the unknowns are (v, r, Fx): the drive
force that holds the speed.
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from itertools import product

import casadi as ca
import numpy as np

from .continuation import System
from .errors import SolverError, VdynError
from .models import VehicleModel
from .params import G

POINT_TYPES = ("regular", "fold", "hopf")
RESIDUAL_MAX = 1e-8  # a written equilibrium satisfies max|f| <= this
STABILITY_TOL = 1e-8  # 1/s: max Re(eig) below this counts as stable (a neutral mode, e.g. the speed
# mode of straight running with the drive force held, counts as stable)


# --------------------------------------------------------------------------------------------------
# problem set-up
@dataclass
class Conditions:
    """What is fixed, what is swept, what is unknown."""

    unknowns: list[str]
    sweep: str
    fixed: dict[str, float]


def resolve_conditions(model: VehicleModel, sweep: str, fixed: dict[str, float]) -> Conditions:
    """Work out the unknowns from the swept and fixed quantities (see module docstring)."""
    model.kind(sweep)  # raises on unknown names
    for name in fixed:
        model.kind(name)
    if sweep in fixed:
        raise VdynError(f"--fix {sweep} conflicts with --sweep {sweep}: a quantity is either fixed or swept")
    fixed = dict(fixed)
    for name, value in model.defaults.items():
        if name != sweep:
            fixed.setdefault(name, value)
    for name in model.param_names:
        if name != sweep and name not in fixed:
            raise VdynError(f"--fix {name}=...: model {model.name} needs a value for parameter '{name}'")
    unknowns = [q for q in model.state_names + model.input_names if q not in fixed and q != sweep]
    if len(unknowns) != model.n_states:
        raise VdynError(
            f"--fix/--sweep: model {model.name} has {model.n_states} equilibrium equations but "
            f"{len(unknowns)} unknowns ({', '.join(unknowns) or 'none'}); fix or free quantities so that "
            f"exactly {model.n_states} remain (e.g. --fix u=8 --sweep delta_deg=-30:30)")
    for name in ("u", "mu"):
        if name in fixed and fixed[name] <= 0:
            raise VdynError(f"--fix {name}={fixed[name]:g}: must be positive")
    return Conditions(unknowns=unknowns, sweep=sweep, fixed=fixed)


def _model_constraints(model: VehicleModel, x, inp, p) -> ca.SX:
    """Validity conditions (>= 0): drive force within the friction limit of each driven tire, loads >= 0."""
    out = model.out_fun.call([x, inp, p])
    o = dict(zip(model.outputs, out))
    mu = p[model.param_names.index("mu")]
    # every wheel rolls forward, slip angle below 89 deg (the tire models hold for |alpha| < 90 deg)
    cons = [o["cos_alpha_min"] - math.cos(math.radians(89.0))]
    if model.name == "bicycle3":
        cons.append(1 - (o["Fx_rear"] / (mu * o["Fz_rear"])) ** 2)
    elif model.name == "fourwheel3":
        for w in ("rl", "rr"):
            cons.append(1 - (o[f"Fx_{w}"] / (mu * o[f"Fz_{w}"])) ** 2)
        for w in ("fl", "fr", "rl", "rr"):
            cons.append(o[f"Fz_{w}"] / (model.vehicle.chassis.m * G))
    return ca.vertcat(*cons)


def build_system(model: VehicleModel, cond: Conditions, c_names: list[str] | None = None) -> System:
    """The equilibrium system f(x, inp, p) = 0 in the unknowns of ``cond``, swept quantity as parameter."""
    c_names = c_names or sorted(cond.fixed)
    y = ca.SX.sym("y", len(cond.unknowns))
    lam = ca.SX.sym("lam")
    c = ca.SX.sym("c", len(c_names))
    env = {name: y[i] for i, name in enumerate(cond.unknowns)}
    env[cond.sweep] = lam
    env.update({name: c[i] for i, name in enumerate(c_names)})
    x = ca.vertcat(*[env[q] for q in model.state_names])
    inp = ca.vertcat(*[env[q] for q in model.input_names])
    p = ca.vertcat(*[env[q] for q in model.param_names])
    f = model.f_fun(x, inp, p)
    ineq = _model_constraints(model, x, inp, p)
    lo = np.array([model.bounds(q)[0] for q in cond.unknowns])
    hi = np.array([model.bounds(q)[1] for q in cond.unknowns])
    key = f"{model.name}_{'_'.join(cond.unknowns)}_by_{cond.sweep}"
    return System(name=key, y=y, lam=lam, c=c, G=f, y_names=list(cond.unknowns), lam_name=cond.sweep,
                  c_names=c_names, y_scale=np.array([model.scale(q) for q in cond.unknowns]),
                  lam_scale=model.scale(cond.sweep), y_lo=lo, y_hi=hi, ineq=ineq, lam_bounds=model.bounds(cond.sweep))


def _seed_box(model: VehicleModel, cond: Conditions, lam: float) -> list[np.ndarray]:
    """Grids of starting values per unknown: physically plausible ranges for cornering."""
    vals = {**cond.fixed, cond.sweep: lam}
    u = vals.get("u", 10.0)
    mu = vals.get("mu", model.vehicle.mu)
    ch = model.vehicle.chassis
    small = len(cond.unknowns) <= 2
    n_each = 7 if small else 4
    grids = []
    for q in cond.unknowns:
        if q == "v":  # sideslip up to +-80 deg: drifting equilibria reach large beta
            grids.append(u * np.tan(np.deg2rad(np.linspace(-80, 80, 9 if small else 7))))
        elif q == "r":
            rmax = 1.2 * mu * G / max(u, 1.0)
            grids.append(np.linspace(-rmax, rmax, n_each if small else 5))
        elif q == "u":
            grids.append(np.linspace(2.0, 30.0, n_each))
        elif q == "Fx":
            grids.append(np.linspace(-0.9, 0.9, n_each) * mu * ch.m * G * ch.L1 / ch.L)
        elif q == "delta":
            grids.append(np.deg2rad(np.linspace(-40, 40, n_each)))
        elif q == "dF":
            grids.append(np.linspace(-0.9, 0.9, n_each))
        else:  # transient slip-angle states
            grids.append(np.array([0.0]))
    return grids


# --------------------------------------------------------------------------------------------------
# results
@dataclass
class EquilibriumPoint:
    """One equilibrium (or a located fold / Hopf point)."""

    curve: str
    branch: str
    values: dict[str, float]  # every state, input and parameter (SI)
    beta: float
    stable: bool
    eig_max_real: float
    eigenvalues: np.ndarray
    type: str
    residual: float
    segment: int = 0
    s: float = 0.0  # position along its continuation curve

    def __getitem__(self, key):
        return self.values[key]

    def __str__(self):
        vals = ", ".join(f"{k}={v:.5g}" for k, v in self.values.items())
        return (f"{self.type} {self.branch} [{self.curve}]: {vals}, beta={math.degrees(self.beta):.3f} deg, "
                f"{'stable' if self.stable else 'unstable'} (max Re = {self.eig_max_real:.4g} 1/s)")


@dataclass
class Curve:
    """A dense continuation polyline, for plotting: values per quantity, stability per point."""

    curve: str
    values: dict[str, np.ndarray]
    stable: np.ndarray


_COLUMNS = ("Q", "curve", "branch", "type", "residual", "stable", "max_re", "eigs", "segment", "s")


@dataclass
class EquilibriumResult:
    """Equilibria of one sweep (or a family of sweeps), stored as columns.

    ``Q`` holds every quantity of the model (rows in ``model.quantities`` order), one column per point;
    ``curve``, ``branch``, ``type`` ('regular' | 'fold' | 'hopf'), ``residual`` (max|f|), ``stable``,
    ``max_re`` (largest real part of the eigenvalues of A, 1/s), ``eigs`` (N x n_states) run alongside.
    :attr:`points` gives the same as :class:`EquilibriumPoint` objects.
    """

    model: VehicleModel
    sweep: str
    grid: np.ndarray
    Q: np.ndarray = None
    curve: np.ndarray = None
    branch: np.ndarray = None
    type: np.ndarray = None
    residual: np.ndarray = None
    stable: np.ndarray = None
    max_re: np.ndarray = None
    eigs: np.ndarray = None
    segment: np.ndarray = None
    s: np.ndarray = None
    curves: list[Curve] = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        n_q, n = len(self.model.quantities), self.model.n_states
        empty = {"Q": np.empty((n_q, 0)), "curve": np.empty(0, object), "branch": np.empty(0, object),
                 "type": np.empty(0, object), "residual": np.empty(0), "stable": np.empty(0, bool),
                 "max_re": np.empty(0), "eigs": np.empty((0, n), complex), "segment": np.empty(0, int),
                 "s": np.empty(0)}
        for k, v in empty.items():
            if getattr(self, k) is None:
                setattr(self, k, v)
        self._points = None

    def append(self, block: dict) -> None:
        """Add the columns of another block of points (same model)."""
        for k in _COLUMNS:
            axis = 1 if k == "Q" else 0
            setattr(self, k, np.concatenate([getattr(self, k), block[k]], axis=axis))
        self._points = None

    # -- access ------------------------------------------------------------------------------------
    def value(self, name: str) -> np.ndarray:
        """Column of one quantity (SI)."""
        return self.Q[self.model.quantities.index(name)]

    @property
    def beta(self) -> np.ndarray:
        return np.arctan2(self.value("v"), self.value("u"))

    @property
    def points(self) -> list[EquilibriumPoint]:
        if self._points is None:
            names = self.model.quantities
            beta = self.beta
            self._points = [
                EquilibriumPoint(curve=str(self.curve[k]), branch=str(self.branch[k]),
                                 values=dict(zip(names, map(float, self.Q[:, k]))), beta=float(beta[k]),
                                 stable=bool(self.stable[k]), eig_max_real=float(self.max_re[k]),
                                 eigenvalues=self.eigs[k], type=str(self.type[k]), residual=float(self.residual[k]),
                                 segment=int(self.segment[k]), s=float(self.s[k]))
                for k in range(self.Q.shape[1])]
        return self._points

    @property
    def regular(self) -> list[EquilibriumPoint]:
        return [p for p in self.points if p.type == "regular"]

    @property
    def folds(self) -> list[EquilibriumPoint]:
        return [p for p in self.points if p.type == "fold"]

    @property
    def hopfs(self) -> list[EquilibriumPoint]:
        return [p for p in self.points if p.type == "hopf"]

    def _at_mask(self, value: float, curve: str | None, tol: float = 1e-9) -> np.ndarray:
        mask = (self.type == "regular") & (np.abs(self.value(self.sweep) - value) <= tol * max(1.0, abs(value)))
        if curve is not None:
            mask &= self.curve == curve
        return mask

    def at(self, value: float, curve: str | None = None, tol: float = 1e-9) -> list[EquilibriumPoint]:
        """Regular equilibria at one grid value of the swept quantity."""
        return [self.points[k] for k in np.flatnonzero(self._at_mask(value, curve, tol))]

    def count_per_value(self, curve: str | None = None) -> np.ndarray:
        """Number of regular equilibria at each grid value."""
        lam = self.value(self.sweep)
        mask = self.type == "regular"
        if curve is not None:
            mask &= self.curve == curve
        idx = np.searchsorted(self.grid, lam[mask])
        idx = np.clip(idx, 0, len(self.grid) - 1)
        return np.bincount(idx, minlength=len(self.grid))

    def __len__(self):
        return self.Q.shape[1]

    def __iter__(self):
        return iter(self.points)

    def __str__(self):
        counts = self.count_per_value()
        n_reg = int(np.sum(self.type == "regular"))
        return (f"{n_reg} equilibria of {self.model.name} over {len(self.grid)} values of {self.sweep} "
                f"(per value: min {counts.min() if len(counts) else 0}, max {counts.max() if len(counts) else 0}), "
                f"{int(np.sum(self.type == 'fold'))} folds, {int(np.sum(self.type == 'hopf'))} Hopf points")

    # -- tables ------------------------------------------------------------------------------------
    def columns(self) -> list[str]:
        m = self.model
        cols = ["curve", "branch"] + m.state_names + m.input_names + m.param_names
        cols += ["beta", "delta_deg", "beta_deg", "stable", "eig_max_real", "type", "residual"]
        return cols

    def rows(self) -> list[dict]:
        names = self.model.quantities
        beta = self.beta
        delta = self.value("delta")
        out = []
        for k in range(len(self)):
            row = {"curve": self.curve[k], "branch": self.branch[k]}
            row.update(zip(names, map(float, self.Q[:, k])))
            row.update(beta=float(beta[k]), delta_deg=math.degrees(delta[k]), beta_deg=math.degrees(beta[k]),
                       stable="true" if self.stable[k] else "false", eig_max_real=float(self.max_re[k]),
                       type=self.type[k], residual=float(self.residual[k]))
            out.append(row)
        return out

    def to_csv(self, path) -> None:
        """Write one row per equilibrium and per located fold/Hopf point (SI units)."""
        cols = self.columns()
        with open(path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=cols)
            w.writeheader()
            for row in self.rows():
                w.writerow({k: (f"{v:.12g}" if isinstance(v, float) else v) for k, v in row.items()})

    def to_pandas(self):
        """The table as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - optional
            raise VdynError("to_pandas needs pandas: pip install pandas") from exc
        return pd.DataFrame(self.rows(), columns=self.columns())

    def plot(self, path=None, title: str | None = None):
        """Equilibrium curves (thesis figures 4.1/4.3 style); see :func:`vdyn_sym.plots.plot_equilibria`."""
        from .plots import plot_equilibria

        return plot_equilibria(self, path, title=title)


def classify_array(model: VehicleModel, Q: np.ndarray):
    """Eigenvalues of A = df/dx at each column of Q (rows in ``model.quantities`` order).

    Returns (eigs (N x n), stable (N), largest real part (N)).
    """
    n, ni = model.n_states, len(model.input_names)
    N = Q.shape[1]
    if N == 0:
        return np.empty((0, n)), np.empty(0, bool), np.empty(0)
    A = model.compiled("A").batch(N, Q[:n], Q[n:n + ni], Q[n + ni:])[0]
    A = A.T.reshape(N, n, n).transpose(0, 2, 1)  # column k is A_k flattened column-major -> (N, n, n)
    eigs = np.linalg.eigvals(A)
    max_re = eigs.real.max(axis=1)
    return eigs, max_re < STABILITY_TOL, max_re


def label_branches(Q: np.ndarray, stable: np.ndarray, beta: np.ndarray, names: list[str], sweep: str | None,
                   curve: np.ndarray | None = None) -> np.ndarray:
    """Name equilibria: 'normal' (stable), 'drift-left' (unstable, r > 0), 'drift-right' (unstable, r < 0).

    Several of one name at the same sweep value (and curve) get suffixes '-2', '-3' in order of
    increasing |beta|.
    """
    r = Q[names.index("r")]
    base = np.where(stable, "normal", np.where(r > 0, "drift-left", "drift-right")).astype(object)
    N = Q.shape[1]
    if N < 2:
        return base
    at = np.round(Q[names.index(sweep)], 12) if sweep else np.zeros(N)
    cur = (curve if curve is not None else np.zeros(N, object)).astype(str)
    b = base.astype(str)
    order = np.lexsort((np.abs(beta), b, at, cur))
    same = np.zeros(N, bool)
    same[1:] = (cur[order][1:] == cur[order][:-1]) & (at[order][1:] == at[order][:-1]) & (b[order][1:] == b[order][:-1])
    # rank within each run of equal keys: 1, 2, 3, ...
    run_start = np.maximum.accumulate(np.where(~same, np.arange(N), 0))
    rank = np.arange(N) - run_start + 1
    out = base.copy()
    for k in np.flatnonzero(rank > 1):
        out[order[k]] = f"{b[order[k]]}-{rank[k]}"
    return out


def _dedupe(Y: np.ndarray, scale: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Indices of the distinct columns of Y (scaled values rounded to ``tol``).

    Two copies that straddle a rounding boundary both survive; callers tolerate that (a second seed on
    an already traced curve is skipped).
    """
    if Y.shape[1] == 0:
        return np.empty(0, int)
    _, first = np.unique(np.round(Y / scale[:, None] / tol), axis=1, return_index=True)
    return np.sort(first)


class Tracer:
    """Continuation machinery for one model and one choice of unknowns / sweep (compiled once)."""

    def __init__(self, model: VehicleModel, cond: Conditions):
        self.model = model
        self.cond = cond
        self.c_names = sorted(cond.fixed)
        self.system = build_system(model, cond, self.c_names)
        self._fold = None

    def c_vector(self, fixed: dict[str, float]) -> np.ndarray:
        return np.array([fixed[k] for k in self.c_names], float)

    # -- seeds -------------------------------------------------------------------------------------
    def seeds(self, lam_values, fixed, method: str = "newton") -> list[tuple[float, np.ndarray]]:
        """Distinct equilibria at a few sweep values from a multistart over the state box."""
        c = self.c_vector(fixed)
        cond = Conditions(self.cond.unknowns, self.cond.sweep, fixed)
        starts, lams = [], []
        for lam in lam_values:
            S = np.array(list(product(*_seed_box(self.model, cond, lam)))).T
            starts.append(S)
            lams.append(np.full(S.shape[1], lam))
        starts, lams = np.concatenate(starts, axis=1), np.concatenate(lams)
        if method == "ipopt":
            Y, res, ineq = self._ipopt_multistart(starts, lams, c)
        elif method == "newton":
            # scout pass from every start; the distinct survivors get the full damped Newton
            Y1, res1, _ = self.system.newton(starts, lams, c, which="scout")
            alive = np.flatnonzero(np.isfinite(res1) & (res1 < 1.0) & np.all(np.isfinite(Y1), axis=0))
            key = np.round(np.vstack([Y1[:, alive] / self.system.y_scale[:, None], lams[alive]]), 3)
            _, first = np.unique(key, axis=1, return_index=True)
            alive = alive[first]
            starts, lams = Y1[:, alive], lams[alive]
            Y, res, ineq = self.system.newton(starts, lams, c)
        else:
            raise VdynError(f"--seed {method}: choose newton or ipopt")
        good = (res < 1e-10) & (ineq >= 0) & np.all(np.isfinite(Y), axis=0)
        good &= np.all((Y >= self.system.y_lo[:, None]) & (Y <= self.system.y_hi[:, None]), axis=0)
        out = []
        for lam in lam_values:
            sel = good & (lams == lam)
            Yg = Y[:, sel]
            for k in _dedupe(Yg, self.system.y_scale):
                out.append((lam, Yg[:, k]))
        return out

    def _ipopt_multistart(self, starts, lams, c):
        """Feasibility problems G = 0 solved by IPOPT from every start (the slow, robust seed method)."""
        solver = self._ipopt()
        s = self.system
        Ys = []
        for k in range(starts.shape[1]):
            sol = solver(x0=starts[:, k] / s.y_scale, p=np.concatenate([[lams[k]], c]),
                         lbx=s.y_lo / s.y_scale, ubx=s.y_hi / s.y_scale, lbg=0, ubg=0)
            Ys.append(np.array(sol["x"]).ravel() * s.y_scale)
        Y = np.array(Ys).T
        # polish with Newton and measure residual / validity on the same footing as the Newton seeds
        return s.newton(Y, lams, c)

    def _ipopt(self):
        if getattr(self, "_ipopt_solver", None) is None:
            s = self.system
            ys = ca.SX.sym("ys", s.n)
            pp = ca.vertcat(s.lam, s.c)
            G = ca.substitute([s.G], [s.y], [ys * s.y_scale])[0]
            nlp = {"x": ys, "p": pp, "f": 0.5 * ca.sumsqr(ys) * 1e-12, "g": G}
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 200,
                    "ipopt.tol": 1e-12}
            self._ipopt_solver = ca.nlpsol("seed_ipopt", "ipopt", nlp, opts)
        return self._ipopt_solver

    # -- continuation --------------------------------------------------------------------------------
    def trace_all(self, lam_range, fixed, seed_values=None, seed_method="newton", hmax=0.06):
        """All curves through the seeds: list of (Z (n+1 x K), T) polylines (unscaled values)."""
        s = self.system
        c = self.c_vector(fixed)
        lo, hi = lam_range
        if seed_values is None:
            seed_values = lo + (hi - lo) * np.array([0.05, 0.5, 0.95])
        seeds = self.seeds(seed_values, fixed, seed_method)
        curves = []
        n_seeds_skipped = 0
        for lam, y in seeds:
            zs = np.concatenate([y / s.y_scale, [lam / s.lam_scale]])
            # vertices are at most hmax apart: a point of a traced curve lies within hmax/2 of one
            if any(_near_polyline(zs, Z, s, tol=0.6 * hmax) for Z, _ in curves):
                n_seeds_skipped += 1
                continue
            parts = []
            for direction in (-1.0, 1.0):
                Z, T = s.trace(y, lam, c, lam_range, direction, hmax=hmax)
                parts.append((Z, T))
            (Z1, T1), (Z2, T2) = parts
            if Z1.shape[1] == 0 or Z2.shape[1] == 0:
                continue
            # join: reverse the backward half (dropping its copy of the seed) and append the forward half
            Z = np.concatenate([Z1[:, :0:-1], Z2], axis=1)
            T = np.concatenate([-T1[:, :0:-1], T2], axis=1)
            curves.append((Z, T))
        return curves, len(seeds), n_seeds_skipped

    # -- grid ----------------------------------------------------------------------------------------
    def grid_points(self, curves, grid, fixed):
        """Polished equilibria where each curve crosses each grid value.

        Returns (found, n_failed): ``found`` a dict of arrays ``segment`` (curve index), ``s`` (position
        along the curve), ``lam``, ``Y`` (n x N), ``res``; ``n_failed`` counts crossings whose Newton polish
        did not reach max|f| <= RESIDUAL_MAX (they are left out).
        """
        s = self.system
        guesses, segs, pos, gidx = [], [], [], []
        for ci, (Z, _) in enumerate(curves):
            a, b = Z[-1, :-1], Z[-1, 1:]
            i0 = np.searchsorted(grid, np.minimum(a, b), side="left")
            i1 = np.searchsorted(grid, np.maximum(a, b), side="right")
            cnt = np.where(a == b, 0, i1 - i0)
            seg = np.repeat(np.arange(len(a)), cnt)
            first = np.repeat(i0, cnt)
            offset = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            gi = first + offset
            # a grid value equal to an interior polyline point is counted once (by the earlier segment)
            dup = (grid[gi] == b[seg]) & (seg + 1 < len(a))
            seg, gi = seg[~dup], gi[~dup]
            w = (grid[gi] - a[seg]) / (b[seg] - a[seg])
            guesses.append((1 - w) * Z[:-1, seg] + w * Z[:-1, seg + 1])
            segs.append(np.full(len(seg), ci))
            pos.append(seg + w)
            gidx.append(gi)
        empty = {"segment": np.empty(0, int), "s": np.empty(0), "lam": np.empty(0), "Y": np.empty((s.n, 0)),
                 "res": np.empty(0)}
        if not guesses or sum(len(g) for g in gidx) == 0:
            return empty, 0
        Y0 = np.concatenate(guesses, axis=1)
        gi = np.concatenate(gidx)
        lam = grid[gi]
        c = self.c_vector(fixed)
        Y, res, ineq = s.newton(Y0, lam, c, which="polish")

        def accepted(Y, Yguess, res, ineq):
            ok = (res <= RESIDUAL_MAX) & (ineq >= -1e-12) & np.all(np.isfinite(Y), axis=0)
            # a polished point must stay on its curve (Newton may jump to another branch near folds)
            return ok & (np.max(np.abs((Y - Yguess) / s.y_scale[:, None]), axis=0) <= 0.2)

        ok = accepted(Y, Y0, res, ineq)
        retry = np.flatnonzero(~ok)
        if len(retry):  # the few hard ones (next to folds or the friction limit): damped, safeguarded Newton
            Yr, rr, ir = s.newton(Y0[:, retry], lam[retry], c, which="retry")
            good = accepted(Yr, Y0[:, retry], rr, ir)
            Y[:, retry[good]], res[retry[good]], ineq[retry[good]] = Yr[:, good], rr[good], ir[good]
            ok[retry[good]] = True
        idx = np.flatnonzero(ok)
        # identical equilibria found on overlapping curves: keep one (same grid value, same scaled state)
        Ys = Y[:, idx] / s.y_scale[:, None]
        order = np.lexsort((*np.round(Ys, 6)[::-1], gi[idx]))
        Ys, srt = Ys[:, order], idx[order]
        same = np.zeros(len(srt), bool)
        if len(srt) > 1:
            same[1:] = (gi[srt][1:] == gi[srt][:-1]) & (np.max(np.abs(np.diff(Ys, axis=1)), axis=0) < 1e-6)
        keep = np.sort(srt[~same])
        found = {"segment": np.concatenate(segs)[keep], "s": np.concatenate(pos)[keep], "lam": lam[keep],
                 "Y": Y[:, keep], "res": res[keep]}
        # left out: points whose Newton did not converge; converged points past a validity limit (e.g. the
        # drive force beyond the friction limit, where a curve ends) are simply not equilibria of the model
        failed = ~ok & ~((res <= RESIDUAL_MAX) & (ineq < 0))
        return found, int(np.sum(failed))

    # -- folds -------------------------------------------------------------------------------------
    def fold_system(self) -> System:
        """Moore-Spence system in (y, lam, w): G = 0, G_y w = 0, w.w = 1 (scaled w)."""
        if self._fold is None:
            s = self.system
            n = s.n
            w = ca.SX.sym("w", n)
            ys = ca.SX.sym("ys", n)
            lam_s = ca.SX.sym("ls")
            G = ca.substitute([s.G], [s.y, s.lam], [ys * s.y_scale, lam_s * s.lam_scale])[0]
            Jy = ca.jacobian(G, ys)
            eqs = ca.vertcat(G, ca.mtimes(Jy, w), ca.dot(w, w) - 1)
            y_all = ca.vertcat(ys, lam_s, w)
            # a square system in y_all with no continuation parameter: use a dummy one
            dummy = ca.SX.sym("dummy")
            self._fold = System(
                name="fold_" + s.name, y=y_all, lam=dummy, c=s.c, G=ca.vertcat(eqs[:-1], eqs[-1] + 0 * dummy),
                y_names=s.y_names + [s.lam_name] + [f"w{i}" for i in range(n)], lam_name="dummy",
                c_names=s.c_names, y_scale=np.ones(2 * n + 1), lam_scale=1.0,
                y_lo=np.concatenate([s.y_lo / s.y_scale, [-1e3], -2 * np.ones(n)]),
                y_hi=np.concatenate([s.y_hi / s.y_scale, [1e3], 2 * np.ones(n)]), newton_iterations=8)
        return self._fold

    def locate_folds(self, curves, fixed, lam_range):
        """Fold points where the lam-component of the tangent changes sign: list of (ci, s, lam, y)."""
        s = self.system
        n = s.n
        guesses, meta = [], []
        for ci, (Z, T) in enumerate(curves):
            tl = T[n]
            for k in np.flatnonzero(np.sign(tl[:-1]) * np.sign(tl[1:]) < 0):
                w = tl[k] / (tl[k] - tl[k + 1])
                zg = (1 - w) * Z[:, k] + w * Z[:, k + 1]
                tg = (1 - w) * T[:n, k] + w * T[:n, k + 1]
                tg = tg / np.linalg.norm(tg)
                guesses.append(np.concatenate([zg[:n] / s.y_scale, [zg[n] / s.lam_scale], tg]))
                meta.append((ci, k + w))
        if not guesses:
            return []
        fs = self.fold_system()
        Y, res, _ = fs.newton(np.array(guesses).T, 0.0, self.c_vector(fixed))
        out = []
        lo, hi = lam_range
        for k in range(Y.shape[1]):
            if not (res[k] < 1e-9 and np.all(np.isfinite(Y[:, k]))):
                continue
            y = Y[:n, k] * s.y_scale
            lam = Y[n, k] * s.lam_scale
            # the same fold reached from two overlapping curves is one fold
            if any(np.max(np.abs(Y[:n + 1, k] - np.concatenate([o[3] / s.y_scale, [o[2] / s.lam_scale]]))) < 1e-6
                   for o in out):
                continue
            if lo - 1e-12 <= lam <= hi + 1e-12:
                out.append((meta[k][0], meta[k][1], lam, y, Y[n + 1:, k]))
        return out


def _near_polyline(z: np.ndarray, Z: np.ndarray, s: System, tol: float = 0.02) -> bool:
    """Is scaled point z within tol of the (unscaled) polyline Z?"""
    if Z.shape[1] == 0:
        return False
    Zs = Z / np.concatenate([s.y_scale, [s.lam_scale]])[:, None]
    d = np.min(np.linalg.norm(Zs - z[:, None], axis=0))
    return d < tol


# --------------------------------------------------------------------------------------------------
_TRACERS: dict = {}


def get_tracer(model: VehicleModel, cond: Conditions) -> Tracer:
    """One Tracer (and one compiled system) per model and choice of unknowns/sweep/fixed names."""
    key = (id(model), tuple(cond.unknowns), cond.sweep, tuple(sorted(cond.fixed)))
    if key not in _TRACERS:
        _TRACERS[key] = Tracer(model, cond)
    return _TRACERS[key]


def make_grid(lo: float, hi: float, step: float | None = None, n: int | None = None) -> np.ndarray:
    """Sweep grid from lo to hi inclusive, by ``step`` (or ``n`` values)."""
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        raise VdynError(f"--sweep range {lo:g}:{hi:g} is empty or reversed (need lo < hi)")
    if step is not None:
        if step <= 0:
            raise VdynError(f"--step {step:g}: must be positive")
        k = int(math.floor((hi - lo) / step + 1e-9))
        if k < 1:
            raise VdynError(f"--step {step:g} is larger than the sweep range {lo:g}:{hi:g}")
        grid = lo + step * np.arange(k + 1)
        if hi - grid[-1] > 1e-9 * step:
            grid = np.append(grid, hi)
        return grid
    return np.linspace(lo, hi, n or 301)


def trace_equilibria(model: VehicleModel, sweep: str, lo: float, hi: float, fixed: dict[str, float] | None = None,
                     step: float | None = None, n: int | None = None, curve: str = "",
                     seed_method: str = "newton", hmax: float = 0.06, grid: np.ndarray | None = None,
                     hopf: bool = True, _result: EquilibriumResult | None = None) -> EquilibriumResult:
    """All equilibria of ``model`` while ``sweep`` runs from ``lo`` to ``hi`` (SI units) with ``fixed`` values.

    Parameters
    ----------
    model : VehicleModel
    sweep : str
        Swept quantity: a state (``u``), an input (``delta``, ``Fx``, ``dF``) or a parameter (``mu``).
    lo, hi : float
        Sweep range (SI: rad for delta).
    fixed : dict
        Fixed quantities, e.g. ``{'u': 8.0}``; ``mu`` and ``dF`` default to the vehicle's and 0.
    step, n : float or int, optional
        Grid spacing (or number of grid values) at which equilibria are reported; default 301 values.
    curve : str
        Label of this member of a family (CSV column ``curve``).
    seed_method : {'newton', 'ipopt'}
        Multistart solver for the seeds.
    hopf : bool
        Locate Hopf points (secant iterations on the complex-pair real part).

    Returns
    -------
    EquilibriumResult
        Every equilibrium at each grid value, plus located folds and Hopf points.
    """
    t0 = time.perf_counter()
    cond = resolve_conditions(model, sweep, fixed or {})
    tracer = get_tracer(model, cond)
    grid = make_grid(lo, hi, step, n) if grid is None else np.asarray(grid, float)
    curves, n_seeds, n_skipped = tracer.trace_all((lo, hi), cond.fixed, seed_method=seed_method, hmax=hmax)
    found, n_failed = tracer.grid_points(curves, grid, cond.fixed)
    folds = tracer.locate_folds(curves, cond.fixed, (lo, hi))
    result = _result or EquilibriumResult(model=model, sweep=sweep, grid=grid)
    reg = _block(model, cond, found, "regular", curve)
    result.append(reg)
    fold_block = _block(model, cond, [(f[0], f[1], f[2], f[3], 0.0) for f in folds], "fold", curve)
    if fold_block["Q"].shape[1]:
        fold_block["residual"] = _residuals(model, fold_block["Q"])
    result.append(fold_block)
    n_hopf = 0
    if hopf:
        hb = _locate_hopf(model, tracer, cond, reg, curve)
        n_hopf = hb["Q"].shape[1]
        result.append(hb)
    result.curves += _dense_curves(model, cond, curves, curve, (lo, hi))
    info = result.meta.setdefault("runs", [])
    info.append({"curve": curve, "seeds": n_seeds, "seeds_on_known_curves": n_skipped, "curves": len(curves),
                 "equilibria": reg["Q"].shape[1], "folds": fold_block["Q"].shape[1], "hopf": n_hopf,
                 "grid_points_not_converged": n_failed, "fixed": cond.fixed, "unknowns": cond.unknowns,
                 "elapsed_s": time.perf_counter() - t0})
    return result


def _full_matrix(model, cond, lam, Y):
    """Matrix of all quantities (model order) from sweep values ``lam`` (N) and unknowns ``Y`` (n x N)."""
    N = len(lam)
    rows = []
    for q in model.quantities:
        if q == cond.sweep:
            rows.append(np.asarray(lam, float))
        elif q in cond.unknowns:
            rows.append(Y[cond.unknowns.index(q)])
        else:
            rows.append(np.full(N, cond.fixed[q]))
    return np.array(rows).reshape(len(model.quantities), N)


def _residuals(model, Q):
    n, ni = model.n_states, len(model.input_names)
    F = model.compiled("f").batch(Q.shape[1], Q[:n], Q[n:n + ni], Q[n + ni:])[0]
    return np.max(np.abs(F), axis=0)


def _found(items) -> dict:
    """Arrays of a list of (segment, s, lam, y, residual) tuples."""
    items = list(items)
    return {"segment": np.array([f[0] for f in items], int), "s": np.array([f[1] for f in items], float),
            "lam": np.array([f[2] for f in items], float),
            "Y": np.array([np.asarray(f[3], float) for f in items]).T if items else None,
            "res": np.array([f[4] for f in items], float)}


def _block(model, cond, found, kind, curve):
    """Columns (see EquilibriumResult) from the arrays of :meth:`Tracer.grid_points` (or :func:`_found`)."""
    if not isinstance(found, dict):
        found = _found(found)
    lam = found["lam"]
    N = len(lam)
    Y = found["Y"] if found["Y"] is not None else np.empty((len(cond.unknowns), 0))
    Q = _full_matrix(model, cond, lam, Y)
    eigs, stable, max_re = classify_array(model, Q)
    stable = stable & (kind == "regular")
    beta = np.arctan2(Q[model.quantities.index("v")], Q[model.quantities.index("u")])
    curves = np.full(N, curve, object)
    if kind == "regular":
        branch = label_branches(Q, stable, beta, model.quantities, cond.sweep, curves)
    else:
        branch = np.full(N, kind, object)
    return {"Q": Q, "curve": curves, "branch": branch, "type": np.full(N, kind, object),
            "residual": found["res"], "stable": stable, "max_re": max_re,
            "eigs": eigs.reshape(N, model.n_states), "segment": found["segment"], "s": found["s"]}


def _complex_re(eigs: np.ndarray) -> np.ndarray:
    """Real part of the complex-conjugate pair of each row of eigenvalues (NaN where all are real)."""
    cplx = np.abs(eigs.imag) > 1e-9
    re = np.where(cplx, eigs.real, -np.inf).max(axis=1)
    return np.where(np.isfinite(re), re, np.nan)


def _locate_hopf(model, tracer, cond, reg, curve):
    """Hopf points: along each curve the real part of a complex pair changes sign between neighbours.

    Located by batched regula falsi in the sweep value, every iterate a Newton-polished equilibrium.
    """
    order = np.lexsort((reg["s"], reg["segment"]))
    seg, cre = reg["segment"][order], _complex_re(reg["eigs"][order])
    a, b = order[:-1], order[1:]
    same = seg[:-1] == seg[1:]
    ra, rb = cre[:-1], cre[1:]
    cand = same & np.isfinite(ra) & np.isfinite(rb) & (np.sign(ra) != np.sign(rb))
    a, b, fa, fb = a[cand], b[cand], ra[cand], rb[cand]
    empty = _block(model, cond, [], "hopf", curve)
    if not len(a):
        return empty
    iq = [model.quantities.index(q) for q in cond.unknowns]
    isw = model.quantities.index(cond.sweep)
    la, lb = reg["Q"][isw, a], reg["Q"][isw, b]
    ya, yb = reg["Q"][iq][:, a], reg["Q"][iq][:, b]
    c = tracer.c_vector(cond.fixed)
    for _ in range(10):
        w = fa / (fa - fb)
        lam = la + w * (lb - la)
        Y, res, _ = tracer.system.newton(ya + w * (yb - ya), lam, c, which="polish")
        fr = _complex_re(classify_array(model, _full_matrix(model, cond, lam, Y))[0])
        left = np.sign(fr) == np.sign(fa)
        la, ya, fa = np.where(left, lam, la), np.where(left, Y, ya), np.where(left, fr, fa)
        lb, yb, fb = np.where(left, lb, lam), np.where(left, yb, Y), np.where(left, fb, fr)
    ok = (res <= RESIDUAL_MAX) & np.isfinite(fr) & (np.abs(fr) < 1e-6)
    found = [(int(reg["segment"][a[k]]), float(reg["s"][a[k]]), lam[k], Y[:, k], res[k]) for k in np.flatnonzero(ok)]
    return _block(model, cond, found, "hopf", curve)


def _dense_curves(model, cond, curves, label, lam_range):
    out = []
    for Z, _ in curves:
        Z = Z[:, (Z[-1] >= lam_range[0]) & (Z[-1] <= lam_range[1])]  # only the swept range is drawn
        Q = _full_matrix(model, cond, Z[-1], Z[:-1])
        _, stable, _ = classify_array(model, Q)
        arrays = dict(zip(model.quantities, Q))
        arrays["beta"] = np.arctan2(arrays["v"], arrays["u"])
        out.append(Curve(curve=label, values=arrays, stable=stable))
    return out


def trace_family(model: VehicleModel, sweep: str, lo: float, hi: float, fixed: dict[str, float],
                 family: tuple[str, list] | None = None, progress=None, **kwargs) -> EquilibriumResult:
    """One curve set per value of a second quantity (``family = ('dF', [-0.4, 0, 0.4])``).

    Family values may be surface names when the family quantity is ``surface`` (their mu is used).
    Interrupting (Ctrl-C) keeps the members finished so far; ``result.meta['interrupted']`` says so.
    """
    from .params import get_surface

    fixed = dict(fixed)
    result = None
    members = [(None, "")] if family is None else [(v, f"{family[0]}={v}") for v in family[1]]
    try:
        for i, (value, label) in enumerate(members):
            fx = dict(fixed)
            if family is not None:
                name = family[0]
                if name == "surface":
                    fx["mu"] = get_surface(value).mu
                    label = str(value)
                else:
                    if name == sweep:
                        raise VdynError(f"--family {name}: the family quantity cannot be the swept one")
                    fx[name] = float(value)
            result = trace_equilibria(model, sweep, lo, hi, fx, curve=label, _result=result, **kwargs)
            if progress:
                progress(i + 1, len(members), label)
    except KeyboardInterrupt:
        if result is None:
            raise
        result.meta["interrupted"] = True
    return result


# --------------------------------------------------------------------------------------------------
def find_equilibria(model: VehicleModel, values: dict[str, float], seed_method: str = "newton"):
    """All equilibria at one set of conditions (no sweep): multistart, labelled and classified.

    ``values`` fixes every quantity that is not an unknown (e.g. ``{'u': 8, 'delta': -0.17}`` for
    ``bicycle3``: unknowns v, r, Fx).
    """
    # use the last fixed input/param as a degenerate 'sweep' so the same machinery applies
    candidates = [q for q in ("delta", "mu", "u", "dF") if q in values]
    if not candidates:
        raise VdynError("find_equilibria: fix at least delta (or u, mu, dF)")
    sweep = candidates[0]
    fixed = {k: v for k, v in values.items() if k != sweep}
    cond = resolve_conditions(model, sweep, fixed)
    tracer = get_tracer(model, cond)
    lam = values[sweep]
    seeds = tracer.seeds([lam], cond.fixed, seed_method)
    found = []
    if seeds:
        Y, res, _ = tracer.system.newton(np.array([y for _, y in seeds]).T, lam, tracer.c_vector(cond.fixed))
        found = [(0, 0.0, lam, Y[:, k], res[k]) for k in range(Y.shape[1]) if res[k] <= RESIDUAL_MAX]
    result = EquilibriumResult(model=model, sweep=sweep, grid=np.array([lam]))
    result.append(_block(model, cond, found, "regular", ""))
    return result.points


def select_branch(points: list[EquilibriumPoint], branch: str) -> EquilibriumPoint:
    """Pick an equilibrium by branch name (``normal``, ``drift-left``, ``drift-right``, ...) or index."""
    if not points:
        raise VdynError("no equilibrium exists at these conditions")
    if branch.isdigit():
        k = int(branch)
        if k >= len(points):
            raise VdynError(f"equilibrium {branch}: only {len(points)} equilibria exist here (indices 0..{len(points) - 1})")
        return points[k]
    for p in points:
        if p.branch == branch:
            return p
    raise VdynError(f"no equilibrium '{branch}' here; present are {', '.join(p.branch for p in points)}")


def equilibrium_at(model: VehicleModel, fixed: dict[str, float], branch: str, flag: str = "--branch"
                   ) -> EquilibriumPoint:
    """The equilibrium named ``branch`` at the fixed conditions; the VdynError names ``flag`` and the cause."""
    try:
        return select_branch(find_equilibria(model, fixed), branch)
    except VdynError as exc:
        raise VdynError(f"{flag} {branch}: {exc}") from None


def solve_equilibrium(model: VehicleModel, values: dict[str, float], guess: dict[str, float] | None = None,
                      bounds: dict[str, tuple[float, float]] | None = None) -> EquilibriumPoint:
    """One equilibrium by IPOPT with input bounds (e.g. ``{'Fx': (-2000, 2000), 'delta': (-0.5, 0.5)}``).

    ``values`` fixes quantities as ``--fix`` does (the others are the unknowns); ``guess`` and ``bounds``
    are in SI and name unknowns. Minimises the scaled distance to ``guess`` subject to f = 0, the friction
    limit of the drive force and the bounds, from the guess and from every equilibrium of the Newton
    multistart (:func:`find_equilibria`); returns the converged point nearest the guess. Raises
    :class:`SolverError` when no start converges to a point with max|f| <= 1e-8 within the bounds.
    """
    if not values:
        raise VdynError("--fix: nothing fixed; give the conditions, e.g. --fix u=8 --fix delta_deg=-10")
    # one fixed quantity plays the continuation parameter of the system (any will do)
    sweep = next((q for q in ("delta", "mu", "u", "dF") if q in values), next(iter(values)))
    fixed = {k: v for k, v in values.items() if k != sweep}
    cond = resolve_conditions(model, sweep, fixed)
    for q in guess or {}:
        if q not in cond.unknowns:
            raise VdynError(f"--guess {q}: not an unknown here (unknowns: {', '.join(cond.unknowns)})")
    s = build_system(model, cond)
    ys = ca.SX.sym("ys", s.n)
    y = ys * s.y_scale
    G = ca.substitute([s.G], [s.y], [y])[0]
    ineq = ca.substitute([s.ineq], [s.y], [y])[0] if s.ineq.numel() else ca.SX(0, 1)
    p = ca.vertcat(s.lam, s.c)
    g0 = np.array([(guess or {}).get(q, 0.0) for q in cond.unknowns]) / s.y_scale
    nlp = {"x": ys, "p": p, "f": ca.sumsqr(ys - g0), "g": ca.vertcat(G, ineq)}
    solver = ca.nlpsol("eq_ipopt", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                                                  "ipopt.tol": 1e-12})
    lbx, ubx = s.y_lo / s.y_scale, s.y_hi / s.y_scale
    for q, (a, b) in (bounds or {}).items():
        if q not in cond.unknowns:
            raise VdynError(f"--bound {q}: not an unknown here (unknowns: {', '.join(cond.unknowns)})")
        i = cond.unknowns.index(q)
        if not a < b:
            raise VdynError(f"--bound {q}: empty range {a:g}:{b:g}")
        lbx[i], ubx[i] = max(lbx[i], a / s.y_scale[i]), min(ubx[i], b / s.y_scale[i])
    c = np.array([cond.fixed[k] for k in s.c_names])
    # IPOPT finds a local optimum: start it from the guess and from every equilibrium of the multistart,
    # keep the converged point nearest the guess (the global optimum when the multistart found them all)
    try:
        known = find_equilibria(model, values)
    except VdynError:  # conditions the multistart cannot take: the guess alone
        known = []
    starts = [g0] + [np.array([q[u] for u in cond.unknowns]) / s.y_scale for q in known]
    nlp_args = dict(p=np.concatenate([[values[sweep]], c]), lbx=lbx, ubx=ubx, lbg=np.zeros(s.n + ineq.numel()),
                    ubg=np.concatenate([np.zeros(s.n), np.full(ineq.numel(), np.inf)]))  # f = 0, ineq >= 0
    best, first_status = None, None
    for x0 in starts:
        sol = solver(x0=np.clip(x0, lbx, ubx), **nlp_args)
        yv = np.array(sol["x"]).ravel() * s.y_scale
        res = float(_residuals(model, _full_matrix(model, cond, np.array([values[sweep]]), yv[:, None]))[0])
        first_status = first_status or (solver.stats()["return_status"], res)
        if solver.stats()["success"] and res <= RESIDUAL_MAX and (best is None or float(sol["f"]) < best[0]):
            best = (float(sol["f"]), yv, res)
    if best is None:
        raise SolverError(f"IPOPT did not converge to an equilibrium within the bounds ({first_status[0]} from "
                          f"the guess, max|f| = {first_status[1]:.2e}; also tried from {len(starts) - 1} "
                          "equilibria of the multistart)")
    _, yv, res = best
    result = EquilibriumResult(model=model, sweep=sweep, grid=np.array([values[sweep]]))
    result.append(_block(model, cond, [(0, 0.0, values[sweep], yv, res)], "regular", ""))
    return result.points[0]


# --------------------------------------------------------------------------------------------------
# two-parameter continuation of fold points
@dataclass
class FoldCurves:
    """Fold (saddle-node) curves in the plane of two parameters: ``sweep`` (x) and ``vary`` (y).

    ``curves`` is a list of dicts of arrays (every quantity of the model, plus ``beta``); ``counts`` an
    optional coarse map of the number of equilibria (``count_grid`` = (sweep values, vary values, counts,
    stable counts)).
    """

    model: VehicleModel
    sweep: str
    vary: str
    ranges: tuple
    curves: list[dict]
    count_grid: tuple | None = None
    meta: dict = field(default_factory=dict)

    def columns(self) -> list[str]:
        m = self.model
        return ["curve"] + m.state_names + m.input_names + m.param_names + ["beta", "delta_deg", "beta_deg",
                                                                            "residual", "sigma_min"]

    def to_csv(self, path) -> None:
        """One row per point of every fold curve (SI units)."""
        cols = self.columns()
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for ci, c in enumerate(self.curves):
                for k in range(len(c["beta"])):
                    row = [ci] + [c[q][k] for q in self.model.quantities]
                    row += [c["beta"][k], math.degrees(c["delta"][k]), math.degrees(c["beta"][k]),
                            c["residual"][k], c["sigma_min"][k]]
                    w.writerow([f"{v:.12g}" if isinstance(v, float) else v for v in row])

    def __str__(self):
        n = sum(len(c["beta"]) for c in self.curves)
        return f"{len(self.curves)} fold curves ({n} points) of {self.model.name} in the {self.sweep}-{self.vary} plane"

    def plot(self, path=None, title=None):
        from .plots import plot_folds

        return plot_folds(self, path, title=title)


def _fold_system_2p(tracer: Tracer, vary: str, lam_range) -> System:
    """Moore-Spence system with the sweep value as unknown and ``vary`` as continuation parameter."""
    s = tracer.system
    n = s.n
    iv = s.c_names.index(vary)
    ys, ls, w = ca.SX.sym("ys", n), ca.SX.sym("ls"), ca.SX.sym("w", n)
    v2 = ca.SX.sym("v2")
    others = [k for k in range(len(s.c_names)) if k != iv]
    c2 = ca.SX.sym("c2", len(others))
    cfull = [None] * len(s.c_names)
    for j, k in enumerate(others):
        cfull[k] = c2[j]
    cfull[iv] = v2
    subs_from = [s.y, s.lam, s.c]
    subs_to = [ys * s.y_scale, ls * s.lam_scale, ca.vertcat(*cfull)]
    G = ca.substitute([s.G], subs_from, subs_to)[0]
    Jy = ca.jacobian(G, ys)
    eqs = ca.vertcat(G, ca.mtimes(Jy, w), ca.dot(w, w) - 1)
    ineq = ca.substitute([s.ineq], subs_from, subs_to)[0] if s.ineq.numel() else ca.SX(0, 1)
    lo, hi = lam_range
    model = tracer.model
    return System(
        name=f"fold2_{s.name}_{vary}", y=ca.vertcat(ys, ls, w), lam=v2, c=c2, G=eqs,
        y_names=s.y_names + [s.lam_name] + [f"w{i}" for i in range(n)], lam_name=vary,
        c_names=[s.c_names[k] for k in others], y_scale=np.ones(2 * n + 1), lam_scale=model.scale(vary),
        y_lo=np.concatenate([s.y_lo / s.y_scale, [lo / s.lam_scale], -2 * np.ones(n)]),
        y_hi=np.concatenate([s.y_hi / s.y_scale, [hi / s.lam_scale], 2 * np.ones(n)]), ineq=ineq,
        newton_iterations=8)


def trace_folds(model: VehicleModel, sweep: str, lo: float, hi: float, vary: str, vlo: float, vhi: float,
                fixed: dict[str, float] | None = None, n_seed_values: int = 7, count_map: tuple[int, int] | None = (61, 25),
                hmax: float = 0.05, progress=None) -> FoldCurves:
    """Fold curves in the (sweep, vary) plane, e.g. delta-u or delta-mu: the boundary of the multi-equilibrium region.

    Fold points are found on one-parameter sweeps at ``n_seed_values`` values of ``vary`` and continued
    in ``vary`` on the Moore-Spence system (G = 0, G_y w = 0, |w| = 1). ``count_map = (n_sweep, n_vary)``
    also counts the equilibria on a coarse grid (for the background of the plot); None skips it.
    """
    t0 = time.perf_counter()
    fixed = dict(fixed or {})
    if vary == sweep:
        raise VdynError(f"--vary {vary}: must differ from --sweep {sweep}")
    if vary in fixed:
        raise VdynError(f"--fix {vary} conflicts with --vary {vary}")
    if not vhi > vlo:
        raise VdynError(f"--vary range {vlo:g}:{vhi:g} is empty or reversed (need lo < hi)")
    model.kind(vary)
    vals = np.linspace(vlo, vhi, n_seed_values + 2)[1:-1]
    cond = resolve_conditions(model, sweep, {**fixed, vary: float(vals[0])})
    tracer = get_tracer(model, cond)
    fs = _fold_system_2p(tracer, vary, (lo, hi))
    c2 = np.array([cond.fixed[k] for k in fs.c_names], float)
    n = tracer.system.n
    curves_raw = []
    for i, v in enumerate(vals):
        fx = {**cond.fixed, vary: float(v)}
        curves, _, _ = tracer.trace_all((lo, hi), fx)
        for _, _, lam, y, w in tracer.locate_folds(curves, fx, (lo, hi)):
            y0 = np.concatenate([y / tracer.system.y_scale, [lam / tracer.system.lam_scale], w])
            # the null vector w is defined up to sign: compare curves on (y, sweep, vary) only
            here = np.concatenate([y0[:n + 1], [v / fs.lam_scale]])
            if any(np.min(np.linalg.norm(np.vstack([Z[:n + 1], Z[-1:] / fs.lam_scale]) - here[:, None], axis=0)) < 0.05
                   for Z, _ in curves_raw):
                continue
            parts = [fs.trace(y0, v, c2, (vlo, vhi), d, hmax=hmax) for d in (-1.0, 1.0)]
            (Z1, T1), (Z2, T2) = parts
            if Z1.shape[1] == 0 or Z2.shape[1] == 0:
                continue
            curves_raw.append((np.concatenate([Z1[:, :0:-1], Z2], axis=1), None))
        if progress:
            progress(i + 1, len(vals), f"{vary}={v:g}")
    out = []
    for Z, _ in curves_raw:
        ys, ls, v2 = Z[:n], Z[n], Z[-1]
        keep = (v2 >= vlo - 1e-12) & (v2 <= vhi + 1e-12) & (ls * tracer.system.lam_scale >= lo - 1e-12) & \
            (ls * tracer.system.lam_scale <= hi + 1e-12)
        Y = ys[:, keep] * tracer.system.y_scale[:, None]
        lam = ls[keep] * tracer.system.lam_scale
        Q = _full_matrix(model, cond, lam, Y)
        Q[model.quantities.index(vary)] = v2[keep]  # the continuation parameter of the fold curve
        arrays = dict(zip(model.quantities, Q))
        arrays["beta"] = np.arctan2(arrays["v"], arrays["u"])
        arrays["residual"] = _residuals(model, Q) if Q.shape[1] else np.empty(0)
        arrays["sigma_min"] = _sigma_min(tracer, Q)
        out.append(arrays)
    count_grid = None
    if count_map:
        xs = np.linspace(lo, hi, count_map[0])
        vs = np.linspace(vlo, vhi, count_map[1])
        counts = np.zeros((len(vs), len(xs)), int)
        stable = np.zeros((len(vs), len(xs)), int)
        for j, v in enumerate(vs):
            res = trace_equilibria(model, sweep, lo, hi, {**fixed, vary: float(v)}, grid=xs, hopf=False)
            lamv = res.value(sweep)
            reg = res.type == "regular"
            idx = np.clip(np.searchsorted(xs, lamv[reg] - 1e-12), 0, len(xs) - 1)
            counts[j] = np.bincount(idx, minlength=len(xs))
            stable[j] = np.bincount(idx, weights=res.stable[reg].astype(float), minlength=len(xs)).astype(int)
        count_grid = (xs, vs, counts, stable)
    return FoldCurves(model=model, sweep=sweep, vary=vary, ranges=((lo, hi), (vlo, vhi)), curves=out,
                      count_grid=count_grid, meta={"elapsed_s": time.perf_counter() - t0,
                                                   "fixed": {k: v for k, v in cond.fixed.items() if k != vary}})


def _sigma_min(tracer: Tracer, Q: np.ndarray) -> np.ndarray:
    """Smallest singular value of the equilibrium-system Jacobian dG/dy at each point (0 at a fold)."""
    s = tracer.system
    if "Jy" not in s._cache:
        s._cache["Jy"] = ca.Function("Jy", [s.y, s.lam, s.c], [ca.mtimes(ca.jacobian(s.G, s.y), np.diag(s.y_scale))])
    J = s._cache["Jy"]
    model = tracer.model
    out = []
    for k in range(Q.shape[1]):
        vals = dict(zip(model.quantities, Q[:, k]))
        y = [vals[q] for q in s.y_names]
        c = [vals[q] for q in s.c_names]
        out.append(np.linalg.svd(np.array(J(y, vals[s.lam_name], c)), compute_uv=False).min())
    return np.array(out)
