"""The Python API's arguments checked and brought to one form before anything runs: a keyword
of the wrong shape is a one-line ``TypeError`` that shows the form it takes, numbers of numpy
and the decimal module are numbers (:mod:`tmr_cosim.api`)."""
from __future__ import annotations


def _mapping(value, name: str, example: str) -> dict:
    """``value`` (a keyword of the API) as a dict, or a one-line TypeError that shows the
    form it takes."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise TypeError(f"{name}= takes a dict such as {example}, not {type(value).__name__} "
                        f"{value!r}")
    return value


def _number(value):
    """A parameter value as TOML would give it: numpy's and the decimal module's numbers as
    int or float (the checks then compare them with the FMU's types), anything else as is."""
    import numbers
    from decimal import Decimal

    if isinstance(value, bool) or type(value).__name__ == "bool_":
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, (numbers.Real, Decimal)):
        return float(value)
    return value


def _metric_names(metrics, default) -> list:
    """``metrics=`` as a list of known names: True for the default set, a list of names, or
    nothing; anything else a one-line error naming what is wrong."""
    from .metrics import METRICS

    if metrics is True:
        return list(default)
    if metrics is None or metrics is False:
        return []
    if isinstance(metrics, str) or not hasattr(metrics, "__iter__"):
        raise TypeError(f"metrics= takes True or a list of names such as ['iae_znn_v'], not "
                        f"{type(metrics).__name__} {metrics!r}")
    names, known = list(metrics), METRICS
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"metrics=: no metric {', '.join(map(repr, unknown))} (the metrics "
                         f"are {', '.join(sorted(known))})")
    return names


def _integrals(integrals) -> dict | None:
    """``integrals=`` as ``{name: (a, b or None)}``; a name mapped to one ``"block.port"``
    integrates that variable alone."""
    if integrals is None:
        return None
    integrals = _mapping(integrals, "integrals", "{'e': ('robot.v', 'controller.v_ref')}")
    out = {}
    for name, pair in integrals.items():
        if isinstance(pair, str):
            pair = (pair, None)
        if not (isinstance(pair, (tuple, list)) and len(pair) == 2
                and all(p is None or isinstance(p, str) for p in pair) and pair[0]):
            raise TypeError(f"integrals={{{name!r}: ...}}: expected 'block.port' or "
                            f"('block.port', 'block.port' or None), not {pair!r}")
        out[name] = tuple(pair)
    return out
