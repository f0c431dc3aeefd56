"""The fit's variables: free-parameter names, internal variables, bounds, start values.

Names are the reported ones (``Ts``, ``offset@fixed``, ``J_m@free``); T_S is fitted as the
internal variable T_S - T_C >= 0 (so T_S >= T_C is a box bound). Which friction parameters
a law frees is the model's (:meth:`FrictionModel.free_base`); the offsets, inertias and the
``[fit] free / fixed / per_direction`` rules are the same for every model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ...models.params import LuGreParams
from ..manifest import FitSpec

__all__ = [
    "Par",
    "free_list",
    "pars",
    "internal_value",
    "typical",
    "start_values",
    "stribeck_fields",
]

#: The per-direction (v < 0) names added by ``[fit] per_direction``.
NEG_NAMES = ("Tc_neg", "Ts_neg", "sigma2_neg", "vs_neg")


@dataclass(frozen=True)
class Par:
    """One fitted variable: its reported name, internal variable and box bounds."""

    name: str  # reported name (Ts, offset@fixed, J_m@free, ...)
    internal: str  # internal variable (Ts -> Ts_minus_Tc)
    lo: float
    hi: float


def free_list(model: Any, spec: FitSpec, law: str, rigs: list[str]) -> list[str]:
    """Return the free parameters of ``law`` of ``model`` after ``[fit]``'s rules.

    The law's parameters come first, then the offsets and inertias ``[fit]`` asks for on the
    fitted rigs.
    """
    base = list(model.free_base(law))
    if spec.per_direction:
        base += list(NEG_NAMES)
    if spec.free is not None:
        declared = set(model.declared(spec, law))
        base = [n for n in base if n in declared]
    base = [n for n in base if n not in spec.fixed]
    base += [f"offset@{r}" for r in spec.offset if r in rigs]
    base += [f"J_m@{r}" for r in spec.inertia if r in rigs]
    return base


_LOWER = {
    "Tc": 0.0,
    "Ts": 0.0,
    "sigma2": 0.0,
    "vs": 1e-6,
    "sigma0": 1e-9,
    "k1": 0.0,
    "k2": 0.0,
    "k3": 1e-9,
    "sigma1": 0.0,
}


def pars(names: list[str], spec: FitSpec) -> list[Par]:
    """Return the internal variables of ``names`` and their bounds.

    The bounds are ``[fit] bounds`` over the defaults.
    """
    out = []
    for n in names:
        base = n.split("@")[0]
        internal = base.replace("Ts", "Ts_minus_Tc") if base in ("Ts", "Ts_neg") else base
        key = "Ts_minus_Tc" if base == "Ts" else base
        lo = _LOWER.get(base.replace("_neg", ""), -np.inf)
        if base == "J_m":
            lo = 1e-12
        hi = np.inf
        if key in spec.bounds:
            lo, hi = spec.bounds[key]
        out.append(Par(n, internal, lo, hi))
    return out


def internal_value(name: str, values: dict[str, float]) -> float:
    """Return the internal variable's value (T_S - T_C for ``Ts``) from reported values."""
    base = name.split("@")[0]
    if base == "Ts":
        return values["Ts"] - values["Tc"]
    if base == "Ts_neg":
        return values["Ts_neg"] - values.get("Tc_neg", values["Tc"])
    return values[name]


def typical(name: str, values: dict) -> float:
    """Scale floor of a variable that may start at zero (torques: T_C's magnitude)."""
    base = name.split("@")[0]
    if base in ("Ts", "Ts_neg", "offset"):
        return max(abs(values["Tc"]), 1e-9)
    return 1.0


def start_values(p: LuGreParams) -> dict[str, float]:
    """Every friction value of a start set by name (both sigma_0 laws' names filled)."""
    vals = {
        "Tc": p.Tc,
        "Ts": p.Ts,
        "sigma2": p.sigma2,
        "vs": p.vs,
        "sigma1": p.sigma1,
        "offset": p.offset,
        "Tc_neg": p.negative("Tc"),
        "Ts_neg": p.negative("Ts"),
        "sigma2_neg": p.negative("sigma2"),
        "vs_neg": p.negative("vs"),
    }
    if p.deflection_dependent:
        vals.update(k1=p.k1, k2=p.k2, k3=p.k3, sigma0=p.k1 + p.k2)
    else:
        vals.update(k1=p.sigma0, k2=0.0, k3=1e-3, sigma0=p.sigma0)
    return vals


def stribeck_fields(fit: Any) -> dict[str, Any]:
    """Return the Stribeck-curve fields of a solved fit (shared by the LuGre and classical).

    The fields: T_C, T_S (at least T_C), sigma_2, v_s, the offset (one rig's, or the common
    one) and the negative-direction values where they were fitted.

    Parameters
    ----------
    fit
        A solved fit (its ``values`` and ``names``).

    Returns
    -------
    dict
        Keyword arguments of the parameter set's Stribeck part (``Tc``, ``Ts``, ...).
    """
    v = fit.values
    kw: dict[str, Any] = dict(Tc=v["Tc"], Ts=max(v["Ts"], v["Tc"]), sigma2=v["sigma2"], vs=v["vs"])
    off = [k for k in v if k.startswith("offset@") and k in fit.names]
    if len(off) > 1:
        # one offset per rig: the section's is the fixed-load rig's (the joint's own rig;
        # the free link's offset is reported beside it), where there is one such rig
        fixed = [k for k in off if v.get(f"K_C@{k.split('@')[1]}", 0.0) > 0]
        off = fixed if len(fixed) == 1 else off[:0]
    kw["offset"] = float(v[off[0]]) if len(off) == 1 else float(v.get("offset", 0.0))
    if any(n.endswith("_neg") for n in fit.names):
        kw.update(
            Tc_neg=v["Tc_neg"],
            Ts_neg=max(v["Ts_neg"], v["Tc_neg"]),
            sigma2_neg=v["sigma2_neg"],
            vs_neg=v["vs_neg"],
        )
    return kw
