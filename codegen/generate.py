"""What ``servoforge codegen`` does, as functions a script can call.

:func:`generate_package` designs the MFC of a parameter set, generates, compiles and verifies
the C library (:func:`.package.build_package`), applies the verification gate
(:func:`gate_package`) and writes the package into a result folder (the output-folder rule of
:func:`servoforge.models.outdir.result_dir`: a rerun replaces only what servoforge wrote). The
command is a thin layer over these functions: argument parsing, progress lines and the exit
code (:func:`servoforge.commands.codegen.report_gate`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..models.errors import InputError
from ..models.outdir import result_dir
from ..models.params import LuGreParams
from ..models.paramset import ParameterSet, load_parameter_file, require_units

if TYPE_CHECKING:
    from ..models.params import VerifyParams
    from .package import PackageResult
    from .verify import Gate

__all__ = ["GeneratedPackage", "check_drive", "gate_package", "generate_package", "load_friction"]

#: The result-folder kind (a package is only ever replaced by another package).
KIND = "codegen"


def load_friction(path: str | Path | None, option: str = "friction") -> LuGreParams | None:
    """Load the ``[friction]`` LuGre section of a parameter file (or None for no file).

    Parameters
    ----------
    path
        A parameter file with a LuGre ``[friction]`` section (``servoforge identify``'s
        ``params.toml``, or a preset file such as ``axis-b.toml``), rotary units.
    option
        The option or argument named in error messages (``--friction-L``).

    Returns
    -------
    LuGreParams or None
        The section, or None for no ``path``.

    Raises
    ------
    ParameterError, InputError
        An unreadable or invalid file, linear units, or no LuGre section.
    """
    if path is None:
        return None
    path = Path(path)
    ps = load_parameter_file(path)
    require_units(ps, "rotary", reader=f"{option} (a robot joint's friction)")
    sec = ps.get("friction")
    if not isinstance(sec, LuGreParams):
        raise InputError(
            "the file has no LuGre [friction] section (sigma0 or k1..k3, sigma1, Tc, Ts, "
            "sigma2, vs)",
            path=path,
            field=f"{option} friction",
            hint="give an identified parameter file (servoforge identify writes params.toml) "
            "or a preset file such as axis-b.toml",
        )
    return sec


def check_drive(ps: ParameterSet) -> None:
    """Check that the torque limits and encoders the library needs are in the parameter set.

    Parameters
    ----------
    ps
        The parameter set.

    Raises
    ------
    InputError
        ``[drive_L]`` or ``[drive_U]`` is missing or has no ``counts_per_rev``.
    """
    for link in ("L", "U"):
        drv = ps.get(f"drive_{link}")
        if drv is None or getattr(drv, "counts_per_rev", None) is None:
            raise InputError(
                "the controller library needs the motor torque limit and encoder resolution",
                path=ps.path or ps.name,
                field=f"drive_{link}",
                hint=f"add [drive_{link}] with T_max [N m] and counts_per_rev",
            )


def gate_package(
    ps: ParameterSet,
    metrics: dict,
    vp: VerifyParams,
    *,
    skip: bool,
    progress: Callable[[str], None],
) -> Gate:
    """Return the verdict on a package built by ``build_package`` (``skip``: ``--no-verify``).

    Parameters
    ----------
    ps
        The parameter set.
    metrics
        :func:`~.package.build_package`'s metrics (``sil_nominal`` used).
    vp
        The gate's limits.
    skip
        True: no verification (``--no-verify``).
    progress
        Called with a short message before the robustness computation.

    Returns
    -------
    Gate
        The verdict.
    """
    from .verify import evaluate_gate, robustness, skipped_gate

    if skip:
        return skipped_gate()
    progress("robustness: spectral radius over the [verify] set")
    rob = robustness(ps, vp)
    return evaluate_gate(ps, metrics["sil_nominal"], rob, vp)


def _check_friction_plant(ps: ParameterSet, friction: tuple) -> None:
    """Check that both motors have LuGre friction for the verification's plant (before work)."""
    for link, f in zip("LU", friction, strict=True):
        if f is None and not isinstance(ps.get(f"friction_{link}"), LuGreParams):
            raise InputError(
                "the closed-loop verification with friction compensation simulates LuGre "
                f"friction on both motors, and motor {link} has none",
                path=ps.path or ps.name,
                field=f"friction_{link}",
                hint=f"give motor {link}'s friction too (--friction-{link} FILE; the same file "
                "if the motors are alike), or a [friction_" + link + "] section in the "
                "parameter set, or skip the verification (--no-verify)",
            )


@dataclass
class GeneratedPackage:
    """What :func:`generate_package` wrote and decided.

    Attributes
    ----------
    out
        The package folder.
    package
        The build's result (files written, metrics, summary lines).
    gate
        The verification verdict (``gate.verified``, ``gate.failed``, ``gate.headline()``).
    """

    out: Path
    package: PackageResult
    gate: Gate

    @property
    def verified(self) -> bool:
        """True if every acceptance criterion passed (False if one failed or was skipped)."""
        return bool(self.gate.verified)


def generate_package(
    ps: ParameterSet,
    out: str | Path,
    *,
    friction: tuple[LuGreParams | None, LuGreParams | None] | None = None,
    precision: str | None = None,
    target: str = "host",
    safe_action: str = "zero",
    verify: bool = True,
    pil: bool = False,
    accept_unverified: bool = False,
    provenance: tuple[str, ...] = (),
    progress: Callable[[str], None] | None = None,
    option: str = "out",
    **build_options: Any,
) -> GeneratedPackage:
    """Generate, build, verify and write the controller package (``servoforge codegen``).

    Parameters
    ----------
    ps
        The parameter set (``[arm]``, joints, ``[gains]``, ``[drive_L]``/``[drive_U]`` with
        ``counts_per_rev``; ``[verify]`` for the gate's limits).
    out
        The package folder (created; a rerun replaces only the files servoforge wrote).
    friction
        LuGre sections of motors L and U (:func:`load_friction`) for the friction
        compensation, or None.
    precision
        ``"single"`` or ``"double"``; None: single for ``cortex-m4``, double for ``host``.
    target, safe_action
        As ``--target`` (``"host"``, ``"cortex-m4"``) and ``--safe-action`` (``"zero"``,
        ``"hold"``).
    verify
        False skips the closed-loop verification (the package is marked NOT-VERIFIED).
    pil
        Also run the nominal move on the firmware example under qemu-system-arm
        (``--pil``; Cortex-M4 single precision only, see :func:`.pil.check_pil_args`).
    accept_unverified
        Mark a package whose gate failed as accepted-unverified (``--accept-unverified``); the
        package is written either way.
    provenance
        Extra lines for the package's provenance (the command adds target and safe action).
    progress
        Called with a line per step.
    option
        The name of ``out`` in error messages.
    build_options
        Passed on to :func:`.package.build_package` (``m4_parts``, and options newer than
        this wrapper).

    Returns
    -------
    GeneratedPackage
        ``.gate.verified`` is the verdict: a failed criterion is a result, not an exception.

    Raises
    ------
    InputError, ParameterError
        A parameter set without the drive data, a bad ``[verify]`` section, an output folder
        that is a file, foreign or of another kind; nothing is written then.
    """
    from .package import build_package
    from .verify import mark_package, verify_params

    say = progress or (lambda s: None)
    check_drive(ps)
    if precision is None:
        precision = "single" if target == "cortex-m4" else "double"
    fr = friction if friction is not None and any(f is not None for f in friction) else None
    if fr is not None and verify:
        _check_friction_plant(ps, fr)
    out = Path(out)
    with result_dir(out, kind=KIND, option=option) as tmp:
        vp = verify_params(ps)  # a bad [verify] section fails before any work
        res = build_package(
            ps,
            tmp,
            precision=precision,
            target=target,
            friction=fr,
            safe_action=safe_action,
            provenance=tuple(provenance),
            verify=verify,
            pil=pil,
            progress=say,
            **build_options,
        )
        gate = gate_package(ps, res.metrics, vp, skip=not verify, progress=say)
        mark_package(tmp, gate, accepted=accept_unverified)
    return GeneratedPackage(out, res, gate)
