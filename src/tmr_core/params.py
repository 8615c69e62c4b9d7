"""Parameter range checks shared by the FMUs and the master.

A check is named by a short key (``"positive"``, ``"open01"``, ...) so that the same vocabulary
describes a parameter in the model description, in error messages and in the docs.
"""
from __future__ import annotations

import math

#: key -> (predicate, human-readable allowed range)
CHECKS = {
    "finite": (lambda v: True, "any finite value"),
    "positive": (lambda v: v > 0.0, "> 0"),
    "nonnegative": (lambda v: v >= 0.0, ">= 0"),
    "open01": (lambda v: 0.0 < v < 1.0, "in (0, 1)"),
    "gt1": (lambda v: v > 1.0, "> 1"),
    # a limit that inf switches off (TrackMotors' torque, rate and traction limits)
    "limit": (lambda v: v > 0.0, "> 0, or inf for no limit"),
}
#: the checks that admit +inf (meaning: no limit)
ALLOWS_INF = frozenset({"limit"})


def check_value(name: str, value, check: str) -> str | None:
    """Problem text for one parameter value, or ``None`` if it is admissible."""
    try:
        fvalue = float(value)
    except OverflowError:
        return f"parameter {name} = {value!r} is too large for a double (allowed: " \
            f"{CHECKS[check][1]})"
    except (TypeError, ValueError):
        return f"parameter {name} = {value!r} is not a number"
    if not math.isfinite(fvalue) and not (fvalue == math.inf and check in ALLOWS_INF):
        return f"parameter {name} = {value!r} is not finite (allowed: {CHECKS[check][1]})"
    predicate, allowed = CHECKS[check]
    if not predicate(fvalue):
        return f"parameter {name} = {value!r} is outside its allowed range: {allowed}"
    return None


def check_fxznn_exponents(l1: float, l2: float) -> list[str]:
    """The FXZNN exponent conditions: l1 > 1, l2 > 0, l1 l2 > 1 and l2 (1 - 1/l1) < 1."""
    problems = []
    if not l1 > 1.0:
        problems.append(f"parameter l1 = {l1!r} is outside its allowed range: > 1 "
                        "(the exponent 1 - 1/l1 must be positive)")
        return problems
    if not l2 > 0.0:
        problems.append(f"parameter l2 = {l2!r} is outside its allowed range: > 0")
        return problems
    if not l1 * l2 > 1.0:
        problems.append(f"parameters l1 = {l1!r}, l2 = {l2!r}: l1 l2 = {l1 * l2!r} must be > 1")
    if not l2 * (1.0 - 1.0 / l1) < 1.0:
        problems.append(f"parameters l1 = {l1!r}, l2 = {l2!r}: l2 (1 - 1/l1) = "
                        f"{l2 * (1.0 - 1.0 / l1)!r} must be < 1")
    return problems


def check_noise_kind(kind) -> list[str]:
    """The noise kind: an index of :data:`tmr_core.sources.NOISE_KINDS`."""
    from .sources import NOISE_KINDS

    if isinstance(kind, bool) or kind not in range(len(NOISE_KINDS)):
        return [f"parameter kind = {kind!r} is outside its allowed range: one of "
                + ", ".join(f"{i} ({n})" for i, n in enumerate(NOISE_KINDS))]
    return []


#: checks over several parameters (or beyond a range): name -> (parameters, function of their
#: values returning problem texts).  The blocks name theirs in ``RELATIONS``; the model
#: description lists them, so that the master checks a scenario before anything starts.
RELATIONS = {
    "fxznn_exponents": (("l1", "l2"), check_fxznn_exponents),
    "noise_kind": (("kind",), check_noise_kind),
}


def relation_problems(name: str, values: dict) -> list[str]:
    """Problem texts of relation ``name`` for ``values`` (its parameters by name)."""
    params, check = RELATIONS[name]
    try:
        return check(*(values[p] for p in params))
    except (TypeError, ValueError, ArithmeticError) as exc:
        return [f"parameters {', '.join(params)}: cannot be checked ({exc})"]
