"""The friction models the NLS engine fits, behind one interface.

A model (:class:`~.lugre.LuGreModel`, :class:`~.classical.ClassicalModel`) says which laws it
fits (``laws``: LuGre's two sigma_0 laws, classical's one), which parameters a law frees
(``free_base``, ``declared``), how logs become residual problems (``prepare``: each problem
carries its residual function), how its variables fill the friction vector (``components``,
``complete_values``), where it starts (``start``), what the procedure's estimate of it is
(``procedure_estimate``), the section it writes (``params``, ``section``) and how it is named
(``law_label``, ``short_label``, ``plot_label``, ``assumptions``, ``notes``, ``smoothing``).
The engine (:mod:`.engine`: problem building, solver, statistics, supports, selection) calls
only this interface, so nothing there depends on which model it fits.
"""

from __future__ import annotations

from typing import Any, Protocol

from ...models.errors import InputError
from ...models.params import LuGreParams
from .classical import ClassicalModel
from .lugre import LuGreModel

__all__ = ["FrictionModel", "MODELS", "get_model", "model_for_section"]


class FrictionModel(Protocol):
    """What the engine needs of a friction model (see the module docstring)."""

    name: str
    section: str

    def laws(self, spec: Any) -> list[str]:
        """Return the laws the model fits under ``[fit]`` ``spec``."""
        ...

    def free_base(self, law: str) -> tuple[str, ...]:
        """Return the friction parameters ``law`` frees (before ``[fit]``'s rules)."""
        ...

    def declared(self, spec: Any, law: str) -> set[str]:
        """Return ``[fit] free`` as names of ``law``'s parameters."""
        ...

    def law_label(self, law: str) -> str:
        """Return ``law`` as named in messages."""
        ...

    def short_label(self, law: str, smoothing: dict | None = None) -> str:
        """Return ``law`` as named in the summary."""
        ...

    def plot_label(self, law: str) -> str:
        """Return ``law`` as named in plot titles."""
        ...

    def prepare(self, logs: list, spec: Any, **kw: Any) -> list:
        """Turn ``logs`` into residual problems (each carries its residual function)."""
        ...

    def components(self, law: str, val: Any) -> tuple[Any, Any, Any]:
        """Return (k1, k2, k3) of the friction vector from ``law``'s variables ``val``."""
        ...

    def complete_values(self, law: str, vals: dict, start: dict) -> None:
        """Fill in ``vals`` the names ``law`` does not fit (from ``start``)."""
        ...

    def params(self, fit: Any) -> Any:
        """Return the result section (``section``) of a solved fit."""
        ...

    def start(self, proc: Any, manifest: Any, record: dict | None = None) -> LuGreParams:
        """Return the fit's start point from the procedure ``proc`` and ``manifest``."""
        ...

    def procedure_estimate(self, proc: Any) -> Any:
        """Return the procedure's estimate of the model (None without one)."""
        ...

    def smoothing(self, probs: list) -> dict | None:
        """Return the smoothing of the fitted problems ``probs`` (None for a smooth model)."""
        ...

    def notes(self, probs: list) -> list[str]:
        """Return the model's notes for the report."""
        ...

    def assumptions(self, law: str, smoothing: dict | None) -> list[str]:
        """Return the ``[meta] assumptions`` line of a result set."""
        ...


#: The models by their ``[fit] model`` / ``--model`` name.
MODELS: dict[str, FrictionModel] = {m.name: m for m in (LuGreModel(), ClassicalModel())}


def get_model(name: str) -> FrictionModel:
    """Return the model called ``name`` (``[fit] model``).

    Parameters
    ----------
    name
        A key of :data:`MODELS` (``"lugre"``, ``"classical"``).

    Returns
    -------
    FrictionModel
        The model.

    Raises
    ------
    InputError
        An unknown name (field ``fit.model``).
    """
    try:
        return MODELS[name]
    except KeyError:
        raise InputError(
            f"unknown friction model {name!r}",
            field="fit.model",
            hint=f"one of {', '.join(MODELS)}",
        ) from None


def model_for_section(friction: Any) -> FrictionModel:
    """Return the model whose result section ``friction`` is (a LuGre or classical set).

    Parameters
    ----------
    friction
        A result's friction set: :class:`~servoforge.models.params.LuGreParams` or a classical
        (Eq. 4.3) set.

    Returns
    -------
    FrictionModel
        The LuGre model for a LuGre set, else the classical one.
    """
    return MODELS["lugre" if isinstance(friction, LuGreParams) else "classical"]
