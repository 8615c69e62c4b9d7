"""The thin PythonFMU adapter that every block under ``blocks/`` derives from.

A block declares its variables as a tuple of :class:`Var` records and implements up to four
hooks; this base class does the FMI side:

- registers the variables (value reference = position in ``VARIABLES``) and keeps values as
  plain attributes, read and written through fast ``get_real``/``set_real`` overrides;
- writes a model description that other tools can trust: units with ``UnitDefinitions``, a
  description on every variable, ``ModelStructure`` with the real output dependencies and
  ``InitialUnknowns``, a ``DefaultExperiment`` (0 to 120 s) and the co-simulation
  capabilities the block really has (the build then sets a GUID derived from the content, so
  that rebuilds are reproducible);
- in Initialization Mode, recomputes outputs from the inputs just set (FMI 2.0 allows
  set-then-get there), so a master can make initial values consistent in dependency order;
- at ``exitInitializationMode`` checks every parameter and refuses bad ones with an error
  naming the parameter, its value and the allowed range;
- in ``do_step`` calls :meth:`BlockSlave.advance` then :meth:`BlockSlave.compute_outputs`,
  and fails the step (``fmi2Discard``, with a logged message naming the state and the time)
  when a state becomes non-finite;
- input interpolation (blocks with ``INTERPOLATES = True``): ``fmi2SetRealInputDerivatives``
  reaches :meth:`BlockSlave.set_real_input_derivatives`; over the next step the input then
  follows ``u(t) = u(t_k) + du (t - t_k)`` inside the RK4 sub-steps (:meth:`BlockSlave.slopes`),
  and after the step the input holds its end value ``u(t_k) + du h``.  A derivative applies to
  the one step that follows it; a host that sets none gets held inputs, exactly as before;
- FMU states (``fmi2GetFMUstate``/``fmi2SetFMUstate``): a snapshot of everything the block
  holds, so a restored instance continues bit for bit as the original did;
- the fast accessors :meth:`BlockSlave._tmr_real_getter` / ``_tmr_real_setter``, which the
  project's runtime (tmr-fmi2) calls instead of ``get_real``/``set_real`` outside
  Initialization Mode.

Hooks for subclasses:

``extra_checks()``     list of problem strings beyond the per-parameter range checks
``reset_state()``      set the initial state from parameters and the current inputs
``advance(t, h)``      integrate the state over ``[t, t + h]``, the inputs held (or ramped, see
                       :meth:`BlockSlave.slopes`)
``compute_outputs()``  write the outputs from the state and the current inputs

Outputs of algebraic blocks are thus computed in ``do_step`` from the inputs set before the
step, as the FMI 2.0 rule (no get after set without a ``doStep`` in between) requires.

The FMUs carry the project's runtime, tmr-fmi2 (:mod:`tmr_cosim.runtime`), which reports a
Python exception as ``fmi2Error`` with its message.  Where the build fell back to PythonFMU
0.7.0's stock binary (no C compiler), that binary finds the slave class by the literal text
``class Name(Fmi2Slave):`` in the script (so the block scripts import this class under the name
``Fmi2Slave``), maps every exception to ``fmi2Fatal`` and loses its text: there the blocks log
their message before raising, and :func:`pin_module_globals` offsets its reference-count bug.
A slave knows which runtime hosts it from the ``fmi_runtime`` keyword the runtime passes.
"""
from __future__ import annotations

import math
import sys
from functools import partial
from types import MethodType
from xml.etree.ElementTree import Element

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from .accessors import accessor as _accessor
from .mathfn import StepTooLong, first_non_finite, substeps
from .me_slave import ModelExchangeHooks
from .ramps import InputRamps
from .params import RELATIONS, check_value, relation_problems
from .variables import INPUT, OUTPUT, PARAMETER, UNITS, Var, inp, out, param  # noqa: F401

#: References that offset a reference-count bug of PythonFMU 0.7.0's stock binary (the fallback
#: runtime only).  At every fmi2Instantiate its ``findClass`` re-executes the slave script in
#: the module's globals, then calls ``Py_DECREF`` on that ``__dict__``, a borrowed reference
#: (``PyModule_GetDict``): after an instance or two the module's globals are freed and the
#: process crashes.  The script's class statement runs once per execution, so
#: ``__init_subclass__`` adds the one reference that the loader will take away.  The project's
#: runtime executes a script once per extraction, marks its module with ``__tmr_runtime__``
#: and needs none of this.
_MODULE_DICT_PINS = []


def pin_module_globals(namespace: dict) -> None:
    """For a slave script that does not derive from :class:`BlockSlave`: call
    ``pin_module_globals(globals())`` at module level.  Under PythonFMU's stock binary it
    offsets the loader's bug (it runs at every instantiation); under tmr-fmi2 it does nothing."""
    if not namespace.get("__tmr_runtime__"):
        _MODULE_DICT_PINS.append(namespace)


_CAUSALITY = {PARAMETER: Fmi2Causality.parameter, INPUT: Fmi2Causality.input,
              OUTPUT: Fmi2Causality.output}


def _where(t: float, h: float) -> str:
    return f"in the step from t = {t:.9g} s to t = {t + h:.9g} s (step {h:.3g} s)"


class BlockSlave(InputRamps, ModelExchangeHooks, Fmi2Slave):
    """Base of every block FMU; see the module docstring."""

    VARIABLES: tuple = ()
    #: names of the state components, for messages about non-finite states
    STATE_NAMES: tuple = ()
    #: True where the block follows input derivatives inside its step (canInterpolateInputs)
    INTERPOLATES: bool = False
    #: the inputs the block asks for at its RK4 stages under an FMI 3.0 host that answers
    #: intermediate updates (:meth:`stage_inputs`); its FMI 3.0 FMU declares them
    #: ``intermediateUpdate`` (tmr_cosim.fmi3_export)
    ASKED_INPUTS: tuple = ()
    #: (ask, value references) given by tmr-fmi3 where the host answers intermediate updates
    _tmr_intermediate = None
    #: checks over several parameters: keys of tmr_core.params.RELATIONS
    RELATIONS: tuple = ()
    #: the block's C kernel, a class of tmr_core.kernels that steps it where the core is
    #: compiled (None: its Python hooks step it; tmr_core.kernel_use.kernel_for says which)
    KERNEL: str | None = None
    #: True where the block also serves Model Exchange (its FMU declares it): the state is
    #: ``self.state`` (``STATE_NAMES``), :meth:`derivatives` its time derivative
    MODEL_EXCHANGE: bool = True
    author = "tmr-cosim"
    license = "MIT"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=120.0, step_size=1e-4)

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.INTERPOLATES and not cls.ASKED_INPUTS:  # FMI 3.0 follows the same lines: a
            #   block that interpolates asks for every Real input by intermediate update
            #   (:meth:`slopes` serves it where advance() does not call stage_inputs)
            cls.ASKED_INPUTS = tuple(v.name for v in cls.VARIABLES
                                     if v.causality == INPUT and v.type == "Real")
        module = sys.modules.get(cls.__module__)
        if module is not None:
            pin_module_globals(vars(module))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        #: the FMI runtime hosting this slave ("tmr-fmi2 ..."), None under PythonFMU's binary
        self.fmi_runtime = kwargs.get("fmi_runtime")
        self.description = (type(self).__doc__ or "").strip().splitlines()[0]
        self.state = ()
        self.time = 0.0
        self._init_mode = False
        self._dirty = True
        self._slopes = {}
        self._ramp = None  # (names, slopes, end-of-step updater) when set in one call
        self._ramp_setters = {}
        self._real_get = {}
        self._real_set = {}
        self._inputs = {}
        self._derivative_names = {}
        self._getters = {}
        self._setters = {}
        self._last_get = self._last_set = (None, None)
        self._core_said = False
        self._step = None  # (t, h) of the step under way
        #: the C kernel that steps the block after initialization (None: the Python path),
        #: and which path that is, in words
        self._kernel, self.step_path = None, ""
        #: Model Exchange: made for it (tmr-fmi2's _tmr_me_start), and the outputs (and the
        #: derivatives) stale since the time, the states or an input changed
        self._me = False
        self._me_stale = self._me_derivatives_stale = True
        for var in self.VARIABLES:
            setattr(self, var.name, int(var.start) if var.type == "Integer" else float(var.start))
            cls = Integer if var.type == "Integer" else Real
            kw = dict(causality=_CAUSALITY[var.causality], description=var.description)
            if var.causality == PARAMETER:
                kw["variability"] = Fmi2Variability.fixed
            self.register_variable(cls(var.name, **kw))
            vr = len(self.vars) - 1
            if var.type == "Real":
                self._real_get[vr] = var.name
                if var.causality != OUTPUT:
                    self._real_set[vr] = var.name
                if var.causality == INPUT:
                    self._inputs[vr] = var.name
        # the state derivatives der(<state>): after the time variable of FMI 3.0 (the value
        # reference after the last variable), read only, under Model Exchange
        first = len(self.vars) + 1
        for i, name in enumerate(self.STATE_NAMES if self.MODEL_EXCHANGE else ()):
            setattr(self, f"_der_{i}", 0.0)
            self._real_get[first + i] = f"_der_{i}"

    # ----------------------------------------------------------------- hooks
    def extra_checks(self) -> list:
        """The block's relations (``RELATIONS``); a block may add more."""
        return [p for r in self.RELATIONS for p in relation_problems(
            r, {n: getattr(self, n) for n in RELATIONS[r][0]})]

    def reset_state(self) -> None:
        pass

    def advance(self, t: float, h: float) -> None:
        pass

    def compute_outputs(self) -> None:
        pass

    # ------------------------------------------------------- fast value access
    # get_real/set_real compile an accessor per list of value references the first time they
    # see it (see _accessor) and try the last one first: a master asks for the same list every
    # step.  PythonFMU's binary passes a new list each call; tmr-fmi2 passes the same tuple and,
    # outside Initialization Mode, calls the accessors of _tmr_real_getter/_tmr_real_setter
    # directly.
    def _accessor_for(self, vrs, what):
        cache, table = (self._getters, self._real_get) if what == "get" else \
            (self._setters, self._real_set)
        key = tuple(vrs)
        fn = cache.get(key)
        if fn is None:  # first use of this set of value references
            fn = cache[key] = _accessor(self._names(key, table, what), what)
        return fn

    def get_real(self, vrs):
        if self._init_mode and self._dirty:
            self._refresh_initial_outputs()
        elif self._me and not self._init_mode:
            self._me_sync()
            self._me_refresh(vrs)
        elif self.STATE_NAMES and max(vrs, default=-1) > len(self.vars):
            # der(<state>) read from a Co-Simulation instance: at its state now
            if self._kernel is not None:
                self._kernel.store(self)
            self._me_derivatives_stale = True
            self._me_refresh(vrs)
        last, getter = self._last_get
        if vrs is not last and vrs != last:
            getter = self._accessor_for(vrs, "get")
            self._last_get = (vrs, getter)
        return getter(self)

    def set_real(self, vrs, values):
        last, setter = self._last_set
        if vrs is not last and vrs != last:
            setter = self._accessor_for(vrs, "set")
            self._last_set = (vrs, setter)
        setter(self, values)
        self._dirty = self._me_stale = self._me_derivatives_stale = True

    def _tmr_real_getter(self, vrs):
        """A function of no arguments returning the values of ``vrs`` (for tmr-fmi2).  Where
        ``vrs`` holds a ``der(<state>)`` variable, :meth:`get_real` itself: the derivatives are
        computed at the state of now, which a C kernel holds (a CS host reading every
        variable, as libcosim does, would otherwise read the values before the kernel's
        steps)."""
        if self.STATE_NAMES and max(vrs, default=-1) > len(self.vars):
            return partial(self.get_real, vrs)
        return MethodType(self._accessor_for(vrs, "get"), self)

    def _tmr_real_setter(self, vrs):
        """A function taking the values of ``vrs`` and storing them (for tmr-fmi2)."""
        return MethodType(self._accessor_for(vrs, "set"), self)

    def _names(self, vrs, table, what):
        """Variable names of ``vrs`` (cached by the callers per tuple of value references).
        The value reference after the last variable is the time (read only): the FMI 3.0
        FMU's independent variable (tmr_cosim.fmi3_export)."""
        if what == "get" and len(self.vars) in vrs:
            table = {**table, len(self.vars): "time"}
        bad = [vr for vr in vrs if vr not in table]
        if bad:
            kind = "Real variables" if what == "get" else "settable Real variables"
            text = (f"{self.modelName} {self.instance_name!r}: {what}_real of value references "
                    f"{bad}, which are not {kind}")
            if not self.fmi_runtime:
                self.log(text, Fmi2Status.error)
            raise KeyError(text)
        return tuple(table[vr] for vr in vrs)

    def set_integer(self, vrs, values):
        super().set_integer(vrs, values)
        self._dirty = self._me_stale = self._me_derivatives_stale = True

    # ------------------------------------------------------------ FMI states
    def setup_experiment(self, start_time=0.0, *args, **kwargs):
        self.time = float(start_time)

    def enter_initialization_mode(self, *args, **kwargs):
        self._init_mode = True
        self._dirty = True
        if not self._core_said:  # which math core runs, once per instance (run.json repeats
            from . import core   # it); not in the constructor: PythonFMU's stock binary
            #                      crashes in fmi2FreeInstance after a log made there
            self.log(f"math core: {core()}", Fmi2Status.ok, category="logStatusOK")
            self._core_said = True

    def _refresh_initial_outputs(self):
        # Parameters may still be wrong here (they are checked at exit); outputs computed
        # from them are provisional, so a failure must not end the instance.
        try:
            self.reset_state()
            self.compute_outputs()
        except (ArithmeticError, ValueError):
            pass
        self._dirty = False

    def parameter_problems(self) -> list:
        problems = []
        for var in self.VARIABLES:
            if var.causality == PARAMETER:
                problem = check_value(var.name, getattr(self, var.name), var.check)
                if problem:
                    problems.append(problem)
        if not problems:
            problems.extend(self.extra_checks())
        return problems

    def exit_initialization_mode(self):
        problems = self.parameter_problems()
        if problems:
            where = f"{self.modelName} {self.instance_name!r}: "
            if not self.fmi_runtime:  # PythonFMU's binary loses the exception's text
                for problem in problems:
                    self.log(where + problem, Fmi2Status.error)
            raise ValueError(where + "; ".join(problems))
        self.reset_state()
        self.compute_outputs()
        self._init_mode = False
        self._dirty = False
        self._me_stale, self._me_derivatives_stale = False, True
        from .kernel_use import kernel_for

        self._kernel, self.step_path = kernel_for(self)
        if self._me:  # the host integrates: the kernel serves the outputs and derivatives
            self.step_path = f"Model Exchange ({self.step_path})"
        self.log(f"step: {self.step_path}", Fmi2Status.ok, category="logStatusOK")

    # ------------------------------------------------------------ the C kernel
    def _tmr_kernel(self):
        """What tmr-fmi2 steps after initialization: ``(capsule, kernel)`` of the C kernel
        (tmr_cosim/runtime/tmr_kernel.h), or None (the Python path)."""
        return self._kernel.capsule() if self._kernel is not None else None

    def _tmr_kernel_failed(self, code: int, t: float, h: float) -> None:
        """The C kernel's step from ``t`` failed (``code``: tmr_kernel.h's TMR_KS_*): the
        slave takes the kernel's values and logs what went wrong, in the Python path's
        words."""
        self._kernel.store(self)
        if code == 2:  # too many RK4 sub-steps: the message substeps raises
            try:
                substeps(h, self.max_step)
            except StepTooLong as exc:
                self._fail(f"the computation failed {_where(t, h)}: {exc}", hint=False)
            return
        self._state_failed(t, h)

    def do_step(self, current_time, step_size):
        slopes = self._slopes
        self._step = (current_time, step_size)
        try:
            self.advance(current_time, step_size)
            slopes = slopes or self._slopes  # asked under FMI 3.0 (_asked_slopes)
            if slopes:  # the inputs end the step at the end of their ramps
                ramp = self._ramp
                if ramp is not None:
                    ramp[2](self, step_size, ramp[1])
                else:
                    for name, slope in slopes.items():
                        setattr(self, name, getattr(self, name) + slope * step_size)
            self.compute_outputs()
        except (ArithmeticError, ValueError) as exc:
            what = (f"overflow ({exc.args[-1]})" if isinstance(exc, OverflowError) and exc.args
                    else str(exc))
            self._fail(f"the computation failed {_where(current_time, step_size)}: {what}",
                       hint=not isinstance(exc, StepTooLong))
            return False
        finally:
            if self._slopes:
                self._slopes = {}
                self._ramp = None
        self.time = current_time + step_size
        state = self.state
        if state and not math.isfinite(sum(state)):  # one test in the common case
            self._state_failed(current_time, step_size)
            return False
        return True

    def _state_failed(self, t, h):
        bad = first_non_finite(self.STATE_NAMES, self.state)
        what = f"state {bad[0]} became {bad[1]}" if bad else "the state overflowed"
        self._fail(f"{what} {_where(t, h)}")

    def _fail(self, what: str, hint: bool = True):
        bad_inputs = [f"{v.name} = {getattr(self, v.name)}" for v in self.VARIABLES
                      if v.causality == INPUT and not math.isfinite(getattr(self, v.name))]
        hint = (f"; non-finite inputs: {', '.join(bad_inputs)}" if bad_inputs else
                "; a smaller communication step (or max_step) may help" if hint else "")
        self.log(f"{self.modelName} {self.instance_name!r}: {what}{hint}", Fmi2Status.error)

    # ----------------------------------------------------------- FMU states
    #: attributes that are caches or bindings, not state: kept as they are by _set_fmu_state
    _NOT_STATE = frozenset({"vars", "log_queue", "_getters", "_setters", "_last_get",
                            "_last_set", "_derivative_names", "_ramp_setters", "_kernel"})

    def _get_fmu_state(self):
        """A snapshot of everything the block holds (``fmi2GetFMUstate``).  The blocks keep
        only immutable values (floats, tuples, frozen parameter records) in their attributes,
        so a shallow copy is a complete one; the pending input derivatives are copied.  A block
        stepped by its C kernel takes the kernel's values first."""
        if self._kernel is not None:
            self._kernel.store(self)
        snapshot = {k: v for k, v in self.__dict__.items() if k not in self._NOT_STATE}
        snapshot["_slopes"] = dict(self._slopes)
        return snapshot

    def _set_fmu_state(self, snapshot):
        self.__dict__.update(snapshot)
        self._slopes = dict(snapshot["_slopes"])
        if self._kernel is not None:  # and the kernel the slave's
            self._kernel.load(self)

    # ------------------------------------------------------ model description
    def to_xml(self, model_options=dict()) -> Element:  # noqa: B006 (PythonFMU's signature)
        """PythonFMU's model description completed (:mod:`tmr_core.description`)."""
        from .description import describe

        return describe(self, super().to_xml(model_options))
