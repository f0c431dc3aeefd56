"""Fleet identification: many joints, many dates, one table, outlier and drift flags.

A fleet file (TOML) lists one entry per identification of one joint on one date::

    [fleet]                          # optional
    name = "plant 3, line 2"
    alpha = 0.05                     # optional: family-wise error rate of the drift flags
    outlier_z = 3.5                  # optional: robust-z threshold of the outlier flags

    [[entry]]
    robot = "R17"                    # robot id (text)
    joint = "J2"                     # joint id (text)
    drive = "SGMAH-A3/HD80"          # drive type: motor + gear; distributions never mix types
    date = 2026-03-01                # TOML date (or "YYYY-MM-DD")
    temperature = 31.5               # optional: gearbox or ambient temperature [deg C]
    manifest = "R17/J2/2026-03-01/manifest.toml"   # relative to the fleet file

Each entry is identified by :func:`servoforge.identify.pipeline.run` (the Sec. 4.3.4
procedure, and the NLS fit with ``--method nls/both``) on its manifest, in a process pool or
on a Dask cluster. A failed entry becomes a row with its reason and does not stop the others.

Intervals. A parameter gets a 95 % interval only where its method gives an honest standard
error: the constant-speed (Stribeck) map's least-squares fit (independent runs, one point
each; Student t with n - 4 degrees of freedom) gives T_C, sigma_2 and v_s per direction. The
integral method's window least squares (Eqs. 4.14-4.26) reuses the same samples in
overlapping windows, so its formal SE understates the error: those values are in the table
without an interval, and so are T_S at break-away, sigma_0(z) and sigma_1.

Flags (all within one drive type):

- outlier: modified z-score 0.6745 (x - median)/MAD (Iglewicz and Hoaglin) beyond
  ``outlier_z`` (default 3.5), among the entries of the same drive type and date when that
  group has at least 5 entries, else among all entries of the drive type.
- drift: for each joint and each pair of consecutive dates, t = (x2 - x1)/sqrt(se1^2 + se2^2)
  for T_C and sigma_2 of each direction of the map, two-sided p-value from Student t with the
  Welch-Satterthwaite degrees of freedom; Holm's step-down correction over every drift test
  of the fleet keeps the family-wise false-flag probability at ``alpha`` (default 0.05).
  Without intervals (no constant-speed map) no drift is computed, and the report says so.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import os
import re
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from ..models.errors import InputError
from ..models.jsonio import write_json
from ..models.paramset import read_user_text
from ..models.tomlcheck import TomlDoc

__all__ = [
    "FleetEntry",
    "Fleet",
    "load_fleet",
    "fleet_from_manifests",
    "fit_entry",
    "run_fleet",
    "FleetResult",
    "outlier_flags",
    "drift_flags",
    "BLAS_ENV",
    "process_pool",
    "warm_up",
]

#: Environment that pins BLAS/OpenMP thread pools to one thread per worker process.
BLAS_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "BLIS_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}

_ENTRY_KEYS = {"robot", "joint", "drive", "date", "temperature", "manifest"}
_FLEET_KEYS = {"name", "alpha", "outlier_z"}
#: Parameters tested for drift (per map label): T_C and sigma_2 of each direction.
DRIFT_PARAMS = ("Tc", "sigma2", "Tc_neg", "sigma2_neg")


@dataclass(frozen=True)
class FleetEntry:
    """One identification: a joint of a robot on a date, and the manifest of its logs."""

    robot: str
    joint: str
    drive: str
    date: _dt.date | None
    manifest: Path
    temperature: float | None = None

    @property
    def id(self) -> str:
        """``robot.joint.date``, safe as a directory name."""
        parts = [self.robot, self.joint, self.date.isoformat() if self.date else "undated"]
        return re.sub(r"[^A-Za-z0-9._-]+", "_", ".".join(parts))


@dataclass
class Fleet:
    """A fleet file's entries and settings."""

    entries: list[FleetEntry]
    name: str = "fleet"
    alpha: float = 0.05
    outlier_z: float = 3.5
    path: Path | None = None


def load_fleet(path: str | Path) -> Fleet:
    """Read and validate a fleet file (schema in the module docstring).

    Parameters
    ----------
    path
        The fleet TOML file.

    Returns
    -------
    Fleet
        Its entries and settings.

    Raises
    ------
    InputError
        Malformed TOML, unknown keys, missing or mistyped fields, duplicate entries, a
        manifest that does not exist; with the file, the entry's line and the field.
    """
    p = Path(path)
    text = read_user_text(p, what="fleet file")
    doc = TomlDoc(p, text)  # a syntax error with its line and column
    data = doc.data
    doc.check_tables(("fleet", "entry"), hint="a fleet file has [fleet] and [[entry]]")
    head = data.get("fleet", {})
    if not isinstance(head, dict):
        raise doc.table_header_err(
            "fleet",
            f"'fleet' must be a table ([fleet]), got {head!r}",
            hint="a fleet file has [fleet] and [[entry]]",
        )
    doc.check_keys(
        head,
        _FLEET_KEYS,
        table="fleet",
        prefix="fleet",
        message="unknown key in [fleet]",
        hint="known: {known}",
    )
    alpha = head.get("alpha", 0.05)
    if not isinstance(alpha, float | int) or not 0 < alpha < 1:
        raise doc.err(
            "alpha must be a number in (0, 1)", table="fleet", key="alpha", field="fleet.alpha"
        )
    oz = head.get("outlier_z", 3.5)
    if not isinstance(oz, float | int) or oz <= 0:
        raise doc.err(
            "outlier_z must be a positive number",
            table="fleet",
            key="outlier_z",
            field="fleet.outlier_z",
        )
    tables = data.get("entry", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables) or not tables:
        raise InputError(
            "the fleet file lists no [[entry]]", path=p, hint="add one per joint and date"
        )
    entries: list[FleetEntry] = []
    seen: dict[str, int] = {}
    for k, t in enumerate(tables):

        def err(msg: str, fld: str | None = None, hint: str | None = None, k=k) -> InputError:
            # at the field's line in the k-th [[entry]] (its header line if it is missing)
            key = fld.split(".")[-1] if fld else None
            return doc.err(msg, table="entry", key=key, nth=k, field=fld, hint=hint)

        doc.check_keys(
            t,
            _ENTRY_KEYS,
            table="entry",
            nth=k,
            prefix="entry",
            message=f"unknown key '{{key}}' in entry {k + 1}",
            hint="known: {known}",
        )
        vals = {}
        for key in ("robot", "joint", "drive", "manifest"):
            v = t.get(key)
            if not isinstance(v, str) or not v.strip():
                raise err(f"entry {k + 1}: '{key}' must be a non-empty string", f"entry.{key}")
            vals[key] = v.strip()
        date = t.get("date")
        if isinstance(date, str):
            try:
                date = _dt.date.fromisoformat(date)
            except ValueError:
                raise err(f"entry {k + 1}: date {date!r} is not YYYY-MM-DD", "entry.date") from None
        elif isinstance(date, _dt.datetime):
            date = date.date()
        elif not isinstance(date, _dt.date):
            raise err(f"entry {k + 1}: 'date' is required (TOML date or YYYY-MM-DD)", "entry.date")
        temp = t.get("temperature")
        if temp is not None and (not isinstance(temp, float | int) or not math.isfinite(temp)):
            raise err(f"entry {k + 1}: temperature must be a number [deg C]", "entry.temperature")
        man = (p.parent / vals["manifest"]).resolve()
        if not man.is_file():
            raise err(
                f"entry {k + 1}: manifest {vals['manifest']!r} does not exist",
                "entry.manifest",
                "paths are relative to the fleet file",
            )
        e = FleetEntry(
            vals["robot"],
            vals["joint"],
            vals["drive"],
            date,
            man,
            None if temp is None else float(temp),
        )
        if e.id in seen:
            raise err(
                f"entry {k + 1} repeats entry {seen[e.id]} ({e.id}): one entry per joint and date",
                "entry.date",
            )
        seen[e.id] = k + 1
        entries.append(e)
    return Fleet(entries, str(head.get("name", p.stem)), float(alpha), float(oz), p)


def fleet_from_manifests(paths: Sequence[str | Path]) -> Fleet:
    """Return a fleet of plain manifests.

    No robot, joint, drive or date: one drive type "unknown".
    """
    entries = []
    seen: set[str] = set()
    for path in paths:
        m = Path(path).resolve()
        if not m.is_file():
            raise InputError("manifest does not exist", path=path)
        robot = m.parent.name or "manifest"
        joint = m.stem
        e = FleetEntry(robot, joint, "unknown", None, m)
        n = 2
        while e.id in seen:
            e = FleetEntry(f"{robot}-{n}", joint, "unknown", None, m)
            n += 1
        seen.add(e.id)
        entries.append(e)
    return Fleet(entries, "manifests")


# -- one entry ------------------------------------------------------------------------------
def _t95(dof: float) -> float:
    return float(stats.t.ppf(0.975, dof))


def _row_from_result(res) -> dict[str, Any]:
    """Table values: every parameter, with se/lo/hi/dof where the method gives an interval."""
    row: dict[str, Any] = {}
    for label, fit in res.maps.items():
        for d, suffix in ((fit.pos, ""), (fit.neg, "_neg")):
            if d is None:
                continue
            dof = d.n - 4
            for name, value, se in (
                ("Tc", d.Tc, d.stderr.get("Tc")),
                ("Ts", d.Ts, None),  # T_S = T_C + D: the fit reports no covariance of the two
                ("sigma2", d.sigma2, d.stderr.get("sigma2")),
                ("vs", d.vs, d.stderr.get("vs") if d.vs_identified else None),
            ):
                key = f"map_{label}.{name}{suffix}"
                row[key] = value
                if se is not None and math.isfinite(se) and dof >= 1:
                    row[key + ":se"] = se
                    row[key + ":dof"] = dof
                    row[key + ":lo"] = value - _t95(dof) * se
                    row[key + ":hi"] = value + _t95(dof) * se
    if res.params is not None and "friction" in res.params.sections:
        f = res.params.friction
        for name in ("Tc", "Ts", "sigma2", "vs", "sigma1", "k1", "k2", "k3", "sigma0"):
            v = getattr(f, name, None)
            if v is not None:
                row[f"friction.{name}"] = float(v)
    return row


def _nls_rows(nres) -> dict[str, Any]:
    """NLS estimates with their sandwich standard errors and intervals (``nls.NAME``)."""
    fit = nres.fit
    row: dict[str, Any] = {"nls.sigma0_law": fit.law}
    for name in fit.names:
        key = f"nls.{name}"
        row[key] = float(fit.estimate[name])
        se, iv = fit.se.get(name), fit.interval.get(name)
        if se is not None and math.isfinite(se) and iv is not None:
            row[key + ":se"] = float(se)
            row[key + ":lo"], row[key + ":hi"] = float(iv[0]), float(iv[1])
    return row


def fit_entry(
    entry: FleetEntry, *, plots: bool = False, method: str = "procedure"
) -> dict[str, Any]:
    """Identify one entry; never raises: a failure is a row with status ``failed: reason``.

    The identification is :func:`servoforge.identify.pipeline.run` on the entry's manifest
    (the same as ``servoforge identify MANIFEST``): ``method`` ``"procedure"`` runs the
    Sec. 4.3.4 steps; ``"nls"`` runs them for starting values and then the NLS fit of the
    manifest's model, whose estimates, sandwich standard errors and intervals go into the
    row as ``nls.NAME`` next to the procedure's values (an NLS failure, or data that cannot
    support it, fails the entry); ``"both"`` (the CLI default) does the same but keeps the
    procedure's row when the data cannot support the NLS fit or it fails, with the reason in
    ``nls_status``. The entry's ``params.toml`` is the pipeline's: loadable, with the rig's
    (fitted) inertia, ``[classical]`` for a classical fit.

    Returns ``{"id", "row", "files"}``: the table row and the entry's result set as
    ``{relative path: bytes}`` (returned, not written, so a remote worker needs no access
    to the output directory).
    """
    from . import pipeline
    from .manifest import load_manifest

    base = {
        "id": entry.id,
        "robot": entry.robot,
        "joint": entry.joint,
        "drive": entry.drive,
        "date": entry.date.isoformat() if entry.date else "",
        "temperature": "" if entry.temperature is None else entry.temperature,
        "manifest": str(entry.manifest),
        "method": method,
    }
    files: dict[str, bytes] = {}
    try:
        man = load_manifest(entry.manifest)
        result = pipeline.run(man, method)
        row = {**base, "status": "ok", **_row_from_result(result.procedure)}
        if method in ("nls", "both"):
            nls = result.nls
            if nls is None:  # the data do not support the NLS fit (both: a warning)
                row["nls_status"] = f"not fitted: {result.warnings[0]}"
            elif nls.failed:
                reason = f"NLS fit did not converge: {nls.result.fit.message}"
                if method == "nls":
                    raise RuntimeError(reason)
                row["nls_status"] = f"not fitted: {reason}"
            else:
                row["nls_status"] = "ok"
                row.update(_nls_rows(nls.result))
        files = result.files(plots=plots)
        if result.failed and result.procedure.params is not None:
            # both: the NLS failed, the procedure's set stands as the entry's parameter file
            files["params.toml"] = result.procedure.params.to_toml().encode()
    except InputError as exc:
        row = {**base, "status": f"failed: {exc}"}
        files = {"error.txt": (str(exc) + "\n").encode()}
    except Exception as exc:  # a bug or a numerical failure in one entry must not stop the fleet
        row = {**base, "status": f"failed: {type(exc).__name__}: {exc}"}
        files = {"error.txt": (f"{type(exc).__name__}: {exc}\n").encode()}
    return {"id": entry.id, "row": row, "files": files}


# -- executors -------------------------------------------------------------------------------
@contextmanager
def process_pool(jobs: int) -> Iterator[Any]:
    """Return a spawned process pool whose workers have BLAS/OpenMP pinned to one thread each.

    spawn, not fork: fresh interpreters read the pinned environment before numpy loads its
    BLAS (a forked child would inherit the parent's thread pools).
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    saved = {k: os.environ.get(k) for k in BLAS_ENV}
    os.environ.update(BLAS_ENV)
    try:
        ex = ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    with ex:
        yield ex


def warm_up(executor: Any, n: int) -> None:
    """Start ``n`` workers and import the identification code in each (for timing)."""
    list(executor.map(_warm, range(n)))


def _warm(_i: int) -> int:
    from . import manifest, pipeline, report  # noqa: F401  (the imports are the point)

    return os.getpid()


def _map_pool(func, entries: list[FleetEntry], jobs: int) -> list[dict]:
    with process_pool(jobs) as ex:
        return list(ex.map(func, entries))


def _map_dask(func, entries: list[FleetEntry], scheduler: Any) -> list[dict]:
    try:
        from distributed import Client
    except ImportError:
        raise InputError(
            "--scheduler needs dask.distributed, which is not installed",
            hint="pip install 'servoforge[dask]'",
        ) from None
    own = not hasattr(scheduler, "submit")
    client = Client(scheduler, timeout="30s") if own else scheduler
    try:
        futs = client.map(func, entries, pure=False)
        return client.gather(futs)
    finally:
        if own:
            client.close()


@dataclass
class FleetResult:
    """Rows, flags and the per-entry result sets of a fleet run."""

    fleet: Fleet
    results: list[dict]
    outliers: list[dict] = field(default_factory=list)
    drift: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def rows(self) -> list[dict]:
        """One table row per entry, in fleet order."""
        return [r["row"] for r in self.results]

    def table_csv(self) -> str:
        """Return the fleet table: fixed columns, then every parameter with se, dof, lo, hi."""
        fixed = [
            "id",
            "robot",
            "joint",
            "drive",
            "date",
            "temperature",
            "status",
            "method",
            "nls_status",
            "manifest",
        ]
        params = sorted({k.split(":")[0] for r in self.rows for k in r if k not in fixed})
        cols = list(fixed)
        for p in params:
            cols += [p, f"{p}:se", f"{p}:dof", f"{p}:lo", f"{p}:hi"]
        cols += ["outlier", "drift"]
        out_by = defaultdict(list)
        for o in self.outliers:
            out_by[o["id"]].append(f"{o['param']} z={o['z']:.1f}")
        dr_by = defaultdict(list)
        for d in self.drift:
            if d["flag"]:
                dr_by[d["id"]].append(f"{d['param']} {d['change']:+.0%} p={d['p']:.1e}")
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        for r in self.rows:
            vals = []
            for c in cols[:-2]:
                v = r.get(c, "")
                vals.append(repr(v) if isinstance(v, float) else v)
            vals += ["; ".join(out_by[r["id"]]), "; ".join(dr_by[r["id"]])]
            w.writerow(vals)
        return buf.getvalue()


def run_fleet(
    fleet: Fleet,
    *,
    jobs: int = 1,
    scheduler: Any = None,
    executor: Any = None,
    plots: bool = False,
    method: str = "procedure",
    progress: Callable[[str], None] | None = None,
) -> FleetResult:
    """Identify every entry (serially, in ``jobs`` processes, or on a Dask scheduler), flag.

    ``scheduler`` is a Dask scheduler address (``tcp://host:port``) or a ``Client``;
    ``executor`` an already running ``concurrent.futures`` executor (e.g. from
    :func:`process_pool`).

    Parameters
    ----------
    fleet
        The fleet (:func:`load_fleet`).
    jobs
        Processes (1: serially).
    scheduler
        A Dask scheduler address or ``Client``, or None.
    executor
        A running executor, or None.
    plots
        Write each entry's plots.
    method
        The identification path of every entry (``procedure``, ``nls``, ...).
    progress
        Called with a line per finished entry.

    Returns
    -------
    FleetResult
        One row per entry, with the outlier and drift flags.
    """
    func = partial(fit_entry, plots=plots, method=method)
    if executor is not None:
        results = list(executor.map(func, fleet.entries))
    elif scheduler is not None:
        if progress:
            progress(f"{len(fleet.entries)} entries to the Dask scheduler")
        results = _map_dask(func, fleet.entries, scheduler)
    elif jobs > 1:
        if progress:
            progress(f"{len(fleet.entries)} entries on {jobs} worker processes")
        results = _map_pool(func, fleet.entries, jobs)
    else:
        results = []
        for k, e in enumerate(fleet.entries, start=1):
            if progress:
                progress(f"[{k}/{len(fleet.entries)}] {e.id}")
            results.append(func(e))
    fr = FleetResult(fleet, results)
    fr.outliers = outlier_flags(fr.rows, fleet.outlier_z)
    fr.drift, notes = drift_flags(fr.rows, fleet.alpha)
    fr.notes.extend(notes)
    return fr


# -- flags -----------------------------------------------------------------------------------
#: Parameters screened for outliers (per map label and for the LuGre set).
OUTLIER_PARAMS = ("Tc", "Ts", "sigma2", "Tc_neg", "Ts_neg", "sigma2_neg", "sigma1")


def _value_params(rows: list[dict]) -> list[str]:
    return sorted(
        {
            k
            for r in rows
            for k, v in r.items()
            if ":" not in k
            and isinstance(v, float)
            and k.startswith(("map_", "friction.", "nls."))
            and k.split(".")[-1] in OUTLIER_PARAMS
        }
    )


def outlier_flags(rows: list[dict], threshold: float = 3.5) -> list[dict]:
    """Flag modified z-scores within a drive type (and date, when >= 5 entries share it)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    flags = []
    by_drive: dict[str, list[dict]] = defaultdict(list)
    for r in ok:
        by_drive[r["drive"]].append(r)
    for drive, rs in by_drive.items():
        by_date: dict[str, list[dict]] = defaultdict(list)
        for r in rs:
            by_date[r["date"]].append(r)
        for r in rs:
            group = by_date[r["date"]] if len(by_date[r["date"]]) >= 5 else rs
            for p in _value_params([r]):
                xs = np.array([g[p] for g in group if isinstance(g.get(p), float)])
                if xs.size < 5:
                    continue
                med = float(np.median(xs))
                mad = float(np.median(np.abs(xs - med)))
                if mad <= 0:
                    continue
                z = 0.6745 * (r[p] - med) / mad
                if abs(z) > threshold:
                    flags.append(
                        {
                            "id": r["id"],
                            "drive": drive,
                            "date": r["date"],
                            "param": p,
                            "value": r[p],
                            "median": med,
                            "z": float(z),
                            "group": "drive+date" if group is not rs else "drive",
                            "n": int(xs.size),
                        }
                    )
    return flags


def _holm(pvals: list[float], alpha: float) -> list[bool]:
    order = np.argsort(pvals)
    m = len(pvals)
    reject = [False] * m
    for rank, i in enumerate(order):
        if pvals[i] <= alpha / (m - rank):
            reject[i] = True
        else:
            break
    return reject


def drift_flags(rows: list[dict], alpha: float = 0.05) -> tuple[list[dict], list[str]]:
    """Consecutive-date changes per joint beyond the combined SE, Holm-corrected at ``alpha``."""
    ok = [r for r in rows if r.get("status") == "ok" and r.get("date")]
    by_joint: dict[tuple, list[dict]] = defaultdict(list)
    for r in ok:
        by_joint[(r["robot"], r["joint"])].append(r)
    tests = []
    untested = 0
    for (robot, joint), rs in sorted(by_joint.items()):
        rs = sorted(rs, key=lambda r: r["date"])
        for a, b in zip(rs[:-1], rs[1:], strict=True):
            if a["drive"] != b["drive"]:
                continue  # a drive swap is not drift
            keys = [
                k
                for k in a
                if ":" not in k
                and (k.startswith("map_") or k.startswith("nls."))
                and k.split(".")[-1] in DRIFT_PARAMS
            ]
            for k in keys:
                if k + ":se" not in a or k + ":se" not in b:
                    untested += 1
                    continue
                s1, s2 = a[k + ":se"], b[k + ":se"]
                se = math.sqrt(s1**2 + s2**2)
                t = (b[k] - a[k]) / se
                if k + ":dof" in a and k + ":dof" in b:
                    n1, n2 = a[k + ":dof"], b[k + ":dof"]
                    dof = se**4 / (s1**4 / n1 + s2**4 / n2)  # Welch-Satterthwaite
                    p = float(2 * stats.t.sf(abs(t), dof))
                else:  # NLS: sandwich SE over many samples, normal reference
                    dof = math.inf
                    p = float(2 * stats.norm.sf(abs(t)))
                tests.append(
                    {
                        "id": b["id"],
                        "robot": robot,
                        "joint": joint,
                        "drive": b["drive"],
                        "from": a["date"],
                        "to": b["date"],
                        "param": k,
                        "before": a[k],
                        "after": b[k],
                        "change": b[k] / a[k] - 1 if a[k] else math.nan,
                        "t": float(t),
                        "dof": float(dof),
                        "p": p,
                    }
                )
    reject = _holm([t["p"] for t in tests], alpha) if tests else []
    for t, rj in zip(tests, reject, strict=True):
        t["flag"] = bool(rj)
    notes = [
        f"drift: {len(tests)} tests (joint x consecutive dates x T_C, sigma_2 per direction), "
        f"Holm step-down at family-wise alpha = {alpha:g}"
    ]
    if untested:
        notes.append(
            f"drift: {untested} parameter changes not tested: no interval (the method gave no "
            "honest standard error, e.g. no constant-speed map in the manifest)"
        )
    if not tests:
        notes.append("drift: nothing tested (needs two dated fits of a joint with intervals)")
    return tests, notes


def write_fleet(fr: FleetResult, tmp: Path, *, plots: bool = True) -> list[str]:
    """Write the per-entry result sets and the fleet files into ``tmp``; return the names."""
    from ..models.paramset import atomic_write_text

    for r in fr.results:
        d = tmp / r["id"]
        for rel, data in r["files"].items():
            target = d / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
    atomic_write_text(tmp / "fleet.csv", fr.table_csv())
    report = {
        "fleet": fr.fleet.name,
        "entries": len(fr.rows),
        "failed": [{"id": r["id"], "status": r["status"]} for r in fr.rows if r["status"] != "ok"],
        "alpha": fr.fleet.alpha,
        "outlier_z": fr.fleet.outlier_z,
        "outliers": fr.outliers,
        "drift": fr.drift,
        "notes": fr.notes,
    }
    write_json(tmp / "fleet_report.json", report)
    atomic_write_text(tmp / "fleet_summary.txt", "\n".join(summary_text(fr)) + "\n")
    names = ["fleet.csv", "fleet_report.json", "fleet_summary.txt"]
    if plots:
        from .fleet_plots import write_fleet_plots

        names += [f"fleet_plots/{p.name}" for p in write_fleet_plots(fr, tmp / "fleet_plots")]
    return names


def summary_text(fr: FleetResult) -> list[str]:
    """Summarize for printing: counts, failures, flags."""
    rows = fr.rows
    n_ok = sum(r["status"] == "ok" for r in rows)
    lines = [
        f"fleet {fr.fleet.name}: {len(rows)} entries, {n_ok} fitted, {len(rows) - n_ok} failed"
    ]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"  FAILED {r['id']}: {r['status'][len('failed: ') :]}")
    flagged = [d for d in fr.drift if d["flag"]]
    lines.append(f"drift flags ({len(flagged)} of {len(fr.drift)} tests):")
    for d in flagged:
        lines.append(
            f"  {d['robot']} {d['joint']} {d['from']} -> {d['to']}: {d['param']} "
            f"{d['before']:.4g} -> {d['after']:.4g} ({d['change']:+.1%}), t = {d['t']:.1f}, "
            f"p = {d['p']:.1e}"
        )
    by_id: dict[str, list[dict]] = defaultdict(list)
    for o in fr.outliers:
        by_id[o["id"]].append(o)
    lines.append(f"outlier flags ({len(by_id)} entries, robust z beyond {fr.fleet.outlier_z:g}):")
    for eid, os_ in by_id.items():
        o = os_[0]
        parts = ", ".join(f"{x['param'].split('.', 1)[1]} {x['z']:+.1f}" for x in os_)
        lines.append(f"  {eid} ({o['drive']}, {o['group']}, n = {o['n']}): {parts}")
    lines += [f"note: {n}" for n in fr.notes]
    return lines
