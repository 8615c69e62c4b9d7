"""The checks of a scenario's Model Exchange settings: a block's own ``solver`` table, and the
one ODE (``[experiment] ode_solver``) with its blocks (tmr_cosim.fmu.ode_group)."""
from __future__ import annotations


def solver_table_problem(scenario, b, iface, path) -> str | None:
    """Why block ``b``'s ``solver`` table cannot apply, or None: it is for a Model Exchange
    block outside the one ODE."""
    ode = scenario.experiment.ode_solver
    if b.solver and iface.kind != "me":
        return ("is for a Model Exchange block, and "
                f"{path.name} runs as Co-Simulation (interface = \"me\" chooses "
                "its Model Exchange interface" + (")" if "me" in iface.kinds else
                                                  ", which it does not have)"))
    if b.solver and ode:
        return (f"the block is integrated in the scenario's one ODE "
                f"(experiment.ode_solver = \"{ode}\"): its own solver table does not "
                "apply; remove one of the two")
    return None


def check_ode_members(c) -> None:
    """With ``ode_solver`` set, at least one block must run as Model Exchange (``c``: the
    scenario's checker, which collects the problem)."""
    ode = c.scenario.experiment.ode_solver
    if ode and c.interfaces and not any(i.kind == "me" for i in c.interfaces.values()):
        c.err("experiment.ode_solver", f"is \"{ode}\", but no block runs as Model Exchange: "
              "give the blocks of the ODE interface = \"me\"",
              origin=c.origins.get(("experiment", "ode_solver")))
