"""The slave protocol of the co-simulation master.

A slave declares its variables (:class:`Variable`: name, causality, unit, start) and follows one
lifecycle, written here once and enforced by :class:`Slave`::

    created --setup(t0)--> ready --publish(t) / do_step(t, h) ...--> ready --terminate()--> done

Within one communication step at time ``t`` the master first sets each slave's inputs and calls
``publish(t)`` (in dependency order for Gauss–Seidel), so that outputs with *direct
feedthrough* are computed from the inputs at ``t``; then it calls ``do_step(t, h)`` on every
slave, which advances the slave's state to ``t + h`` with the inputs held, after which the
outputs *without* feedthrough are those at ``t + h``.

Values move through two plain lists: ``u`` (inputs, in declaration order) and ``y`` (outputs).
The master resolves names to indices once; the inner loop never looks up a string.
"""

from __future__ import annotations

import math
import operator
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from itertools import product
from typing import TYPE_CHECKING, Literal

from cosim.errors import RunError, UnknownNameError, UsageError, UserError

Causality = Literal["input", "output", "parameter"]


class SlaveStateError(UsageError):
    """A slave method was called out of the lifecycle order."""


class SlaveError(RunError):
    """A slave failed inside a step; the message names the slave, the call and the time."""


@dataclass(frozen=True)
class Variable:
    """A declared slave variable.  ``start`` is ``None`` when the variable has no default."""

    name: str
    causality: Causality
    unit: str = ""
    start: float | None = None
    description: str = ""


class Ports:
    """A slave's inputs or outputs, declared once: ``Ports("output", ("x_e", "m"),
    ("chi_d", "rad", 0.0), ...)``.  Each name is an attribute holding its index in the
    slave's ``u`` or ``y`` list (``y[OUT.chi_d] = ...``), so code reads by name and stays
    index-fast; :meth:`variables` gives the declarations for :class:`Slave`."""

    _RESERVED = frozenset({"causality", "names", "units", "starts", "variables", "index",
                           "reader", "writer"})

    def __init__(self, causality: Causality, *specs: tuple[str, str] | tuple[str, str, float]
                 ) -> None:
        self.causality = causality
        self.names = tuple(sp[0] for sp in specs)
        self.units = tuple(sp[1] for sp in specs)
        self.starts = tuple((sp[2] if len(sp) > 2 else 0.0) for sp in specs)
        for i, n in enumerate(self.names):
            if not n.isidentifier() or n in self._RESERVED or n.startswith("_"):
                raise UserError(f"port name {n!r} must be an identifier and not one of "
                                 f"{', '.join(sorted(self._RESERVED))}")
            if n in self.__dict__:
                raise UserError(f"port {n!r} is declared twice")
            setattr(self, n, i)

    def __len__(self) -> int:
        return len(self.names)

    if TYPE_CHECKING:  # the port names are attributes set in __init__
        def __getattr__(self, name: str) -> int: ...

    def index(self, name: str) -> int:
        """The index of port ``name``."""
        return int(getattr(self, name))

    def reader(self, *names: str) -> Callable[[list[float]], tuple[float, ...]]:
        """A C-speed function returning the values of ``names`` from a ``u``/``y`` list, in
        that order: ``qx, qy = READ_Q(self.u)`` with ``READ_Q = IN.reader("x", "y")``."""
        idx = [self.index(n) for n in names]
        if len(idx) == 1:
            (i,) = idx
            return lambda values: (values[i],)
        return operator.itemgetter(*idx)

    def writer(self, *names: str) -> Callable[..., None]:
        """A straight-line function ``write(y, v1, v2, ...)`` storing the values under
        ``names``: ``WRITE(self.y, x_e, y_e)`` with ``WRITE = OUT.writer("x_e", "y_e")``."""
        idx = [self.index(n) for n in names]
        args = ", ".join(f"v{k}" for k in range(len(idx)))
        body = "\n".join(f"    y[{i}] = v{k}" for k, i in enumerate(idx)) or "    pass"
        env: dict[str, object] = {}
        exec(f"def write(y, {args}):\n{body}\n", env)
        return env["write"]  # type: ignore[return-value]

    def variables(self, prefix: str = "") -> list[Variable]:
        """The :class:`Variable` declarations, in order."""
        return [Variable(prefix + n, self.causality, u, s)
                for n, u, s in zip(self.names, self.units, self.starts)]


_CREATED, _READY, _DONE = "created", "ready", "terminated"


class Slave(ABC):
    """Base of every co-simulation slave (Python or FMU).

    Subclasses implement :meth:`_setup`, :meth:`_publish` and :meth:`_do_step`; the public
    methods check the lifecycle and call them.  ``feedthrough_inputs`` names the inputs that
    act on some output within the same instant, ``feedthrough_outputs`` the outputs that
    depend on some input within the instant.
    """

    def __init__(self, name: str, variables: Iterable[Variable]) -> None:
        if not name or "." in name:
            raise UserError(f"slave name {name!r} must be non-empty and contain no '.'")
        self.name = name
        self.variables: tuple[Variable, ...] = tuple(variables)
        self._by_name: dict[str, Variable] = {}
        for v in self.variables:
            if v.name in self._by_name:
                raise UserError(f"slave {name!r} declares variable {v.name!r} twice")
            self._by_name[v.name] = v
        self.inputs = tuple(v for v in self.variables if v.causality == "input")
        self.outputs = tuple(v for v in self.variables if v.causality == "output")
        self.parameters = {v.name: v for v in self.variables if v.causality == "parameter"}
        self.input_index = {v.name: i for i, v in enumerate(self.inputs)}
        self.output_index = {v.name: i for i, v in enumerate(self.outputs)}
        self.u: list[float] = [math.nan if v.start is None else float(v.start)
                               for v in self.inputs]
        self.y: list[float] = [math.nan if v.start is None else float(v.start)
                               for v in self.outputs]
        self.param_values: dict[str, float] = {
            k: (math.nan if v.start is None else float(v.start))
            for k, v in self.parameters.items()}
        self._state = _CREATED

    # --- declared structure ---------------------------------------------------------------
    @property
    def feedthrough_pairs(self) -> frozenset[tuple[str, str]]:
        """The ``(input, output)`` pairs with direct feedthrough: the output depends on the
        input within the same instant (default: every pair; a slave that still declares
        :attr:`feedthrough_inputs` or :attr:`feedthrough_outputs` instead gets the pairs of
        what it declares)."""
        cls = type(self)
        ins: Iterable[str] = (self.feedthrough_inputs
                              if cls.feedthrough_inputs is not Slave.feedthrough_inputs
                              else self.input_index)
        outs: Iterable[str] = (self.feedthrough_outputs
                               if cls.feedthrough_outputs is not Slave.feedthrough_outputs
                               else self.output_index)
        return frozenset(product(ins, outs))

    def _every_pair(self) -> bool:
        """Whether :attr:`feedthrough_pairs` is every input with every output, nothing
        declared: then the sets below are made without listing the pairs (a VS with many
        targets has hundreds of thousands; docs/master.md)."""
        cls = type(self)
        return cls.feedthrough_pairs is Slave.feedthrough_pairs and not _declares_sets(cls)

    @property
    def feedthrough_inputs(self) -> frozenset[str]:
        """Inputs that act on an output within the same instant (of the pairs)."""
        if self._every_pair():
            return frozenset(self.input_index) if self.output_index else frozenset()
        return frozenset(i for i, _ in self.feedthrough_pairs)

    @property
    def feedthrough_outputs(self) -> frozenset[str]:
        """Outputs that depend on an input within the same instant (of the pairs)."""
        if self._every_pair():
            return frozenset(self.output_index) if self.input_index else frozenset()
        return frozenset(o for _, o in self.feedthrough_pairs)

    @property
    def needs_publish(self) -> bool:
        """Whether :meth:`publish` does anything (the master skips it otherwise)."""
        return type(self)._publish is not Slave._publish

    def variable(self, name: str) -> Variable:
        """The declared variable ``name``; ``KeyError`` naming the slave otherwise."""
        if name in self._by_name:
            return self._by_name[name]
        raise UnknownNameError(f"slave {self.name!r} has no variable {name!r}; it has "
                       f"{', '.join(v.name for v in self.variables)}")

    # --- lifecycle ------------------------------------------------------------------------
    def _require(self, state: str, call: str) -> None:
        if self._state != state:
            raise SlaveStateError(f"{self.name}.{call}() called while {self._state}; "
                                  f"allowed only when {state}")

    def setup(self, t0: float) -> None:
        """Apply parameters and initialize at ``t0``; outputs then hold their values at t0."""
        self._require(_CREATED, "setup")
        self._setup(t0)
        self._state = _READY

    def publish(self, t: float) -> None:
        """Compute the outputs at ``t`` from the current inputs (direct feedthrough)."""
        self._require(_READY, "publish")
        self._publish(t)

    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h`` with the current inputs held."""
        self._require(_READY, "do_step")
        if not h > 0.0:
            raise UserError(f"{self.name}.do_step: step size {h} must be positive")
        self._do_step(t, h)

    def hot_calls(self) -> tuple[Callable[[float], None] | None, Callable[[float, float], None]]:
        """The fast path for a master's inner loop: ``(publish, do_step)`` without the
        per-call lifecycle check (``publish`` is ``None`` when the slave has nothing to
        publish).  Checked here instead: allowed only when the slave is ready, and valid until
        :meth:`terminate`; the master guarantees ``h > 0``."""
        self._require(_READY, "hot_calls")
        return (self._publish if self.needs_publish else None), self._do_step

    def terminate(self) -> None:
        """End the slave's life; releases what it holds.  Idempotent."""
        if self._state != _DONE:
            try:
                self._terminate()
            finally:
                self._state = _DONE

    @property
    def state(self) -> str:
        """``created``, ``ready`` or ``terminated``."""
        return self._state

    # --- values by name -------------------------------------------------------------------
    def get(self, name: str) -> float:
        """The current value of an input, output or parameter."""
        if name in self.output_index:
            return self.y[self.output_index[name]]
        if name in self.input_index:
            return self.u[self.input_index[name]]
        if name in self.param_values:
            return self.param_values[name]
        self.variable(name)
        raise AssertionError  # pragma: no cover - variable() raised

    def set(self, name: str, value: float) -> None:
        """Set an input (any time before terminate) or a parameter (before setup)."""
        if name in self.input_index:
            self.u[self.input_index[name]] = float(value)
        elif name in self.param_values:
            if self._state != _CREATED:
                raise SlaveStateError(f"{self.name}: parameter {name!r} can only be set "
                                      f"before setup (the slave is {self._state})")
            self.param_values[name] = float(value)
        elif name in self.output_index:
            raise UserError(f"{self.name}.{name} is an output and cannot be set")
        else:
            self.variable(name)

    def set_many(self, values: Mapping[str, float]) -> None:
        """:meth:`set` for each item."""
        for k, x in values.items():
            self.set(k, x)

    # --- to implement ---------------------------------------------------------------------
    @abstractmethod
    def _setup(self, t0: float) -> None: ...

    def _publish(self, t: float) -> None:  # noqa: B027 - a slave without feedthrough
        """Default: nothing to compute (no direct feedthrough)."""

    @abstractmethod
    def _do_step(self, t: float, h: float) -> None: ...

    def _terminate(self) -> None:  # noqa: B027 - nothing held by default
        """Default: nothing to release."""


class PythonSlave(Slave):
    """Base class for slaves written in Python (guidance, safety filters, controllers).

    Declare ``feedthrough = True`` (the default) when outputs depend on inputs within the
    instant (a controller, a guidance law) and ``False`` for slaves whose outputs are a
    function of their state only (a virtual vessel).  A slave without feedthrough must leave
    its outputs at ``t + h`` at the end of :meth:`_do_step` and at ``t0`` after :meth:`_setup`.
    """

    feedthrough: bool = True

    @property
    def feedthrough_pairs(self) -> frozenset[tuple[str, str]]:
        return super().feedthrough_pairs if self.feedthrough else frozenset()

    def _every_pair(self) -> bool:
        cls = type(self)
        return (self.feedthrough and cls.feedthrough_pairs is PythonSlave.feedthrough_pairs
                and not _declares_sets(cls))

    def _setup(self, t0: float) -> None:
        """Default: nothing to initialize."""


def _declares_sets(cls: type[Slave]) -> bool:
    """Whether a slave class still declares :attr:`Slave.feedthrough_inputs` or
    :attr:`Slave.feedthrough_outputs` itself, not as pairs (docs/master.md)."""
    return (cls.feedthrough_inputs is not Slave.feedthrough_inputs
            or cls.feedthrough_outputs is not Slave.feedthrough_outputs)
