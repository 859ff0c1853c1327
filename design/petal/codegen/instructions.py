"""The one reader of CasADi's instruction list (``Function.instruction_*``).

An SX function is a straight-line program: CasADi evaluates it instruction by instruction on a
work vector, each instruction reading work slots and writing one. Every backend of Petal reads
that program here, once, as a :class:`Program` of :class:`Instruction`, and keeps CasADi's
order and slots, so that each gives the IEEE operations CasADi's virtual machine performs:

* the scalar C printer (:mod:`.c_printer`): one C statement per instruction;
* the vector printer (:mod:`.lanes`): the same statements on a vector of runs;
* the numpy evaluator (:mod:`.numpy_eval`): one numpy operation per instruction on a row of
  samples;
* the lifted plant (:mod:`.lifted_plant`): the same graph with its constants made inputs;
* the certificates (:mod:`petal.certificates.arithmetic`): the same operations on SymPy
  numbers and on intervals.

The last three run the program with :meth:`Program.evaluate`, the one interpreter, given the
operations on their number type.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca

#: CasADi's operation names by number (``casadi.OP_ADD`` …).
OPERATIONS = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
#: The instructions that are not operations: they move values in and out of the work vector.
DATA = ("OP_INPUT", "OP_OUTPUT", "OP_CONST")


@dataclass(frozen=True)
class Instruction:
    """One instruction: ``op`` its CasADi name (``"OP_ADD"``, ``"OP_INPUT"``…) and ``code`` its
    number; ``slot`` the work slot it writes (-1 for ``OP_OUTPUT``); ``operands`` the slots it
    reads (``OP_OUTPUT``: the one it copies out); ``place`` the (input, entry) an ``OP_INPUT``
    reads or the (output, nonzero) an ``OP_OUTPUT`` writes; ``value`` an ``OP_CONST``'s
    constant."""

    op: str
    code: int
    slot: int
    operands: tuple[int, ...] = ()
    place: tuple[int, int] = (-1, -1)
    value: float = 0.0


def _instruction(f: ca.Function, k: int) -> Instruction:
    code = f.instruction_id(k)
    op = OPERATIONS[code]
    a, o = f.instruction_input(k), f.instruction_output(k)
    if op == "OP_INPUT":
        return Instruction(op, code, o[0], (), (a[0], a[1]))
    if op == "OP_OUTPUT":
        return Instruction(op, code, -1, (a[0],), (o[0], o[1]))
    if op == "OP_CONST":
        return Instruction(op, code, o[0], (), value=float(f.instruction_constant(k)))
    return Instruction(op, code, o[0], tuple(s for s in a if s >= 0))


class Program:
    """The instruction list of the SX function ``f``, read once (module docstring)."""

    def __init__(self, f: ca.Function):
        if not f.is_a("SXFunction"):
            raise TypeError(f"{f.name()}: only SX functions have an instruction list to read")
        self.function = f
        self.name = f.name()
        self.work_size = int(f.sz_w())
        self.instructions = tuple(_instruction(f, k) for k in range(f.n_instructions()))

    def __iter__(self):
        return iter(self.instructions)

    def operations(self) -> frozenset[str]:
        """The names of the operations the program uses (not counting :data:`DATA`)."""
        return frozenset(i.op for i in self.instructions if i.op not in DATA)

    def dense_inputs(self) -> bool:
        """Whether every input is dense (the printers read input entry k as ``name[k]``)."""
        f = self.function
        return all(f.sparsity_in(i).is_dense() for i in range(f.n_in()))

    def unwritten(self) -> list[tuple[int, int]]:
        """(output, nonzero) of every output entry no instruction writes (a structural zero of
        the expression that is a nonzero of the output's sparsity), in output order."""
        written = {i.place for i in self.instructions if i.op == "OP_OUTPUT"}
        f = self.function
        return [(i, nz) for i in range(f.n_out()) for nz in range(f.nnz_out(i))
                if (i, nz) not in written]

    def evaluate(self, inputs: Sequence[Sequence[Any]], ops: Mapping[str, Callable],
                 constant: Callable[[float], Any], zero: Any = 0.0,
                 outputs: Sequence[int] | None = None,
                 use: Callable[[Any], Any] | None = None) -> dict[int, list[Any]]:
        """Run the program on another number type: input ``i`` given as the list of its
        entries, ``ops`` the operations by name (each called with the operands' values),
        ``constant`` making a constant's value. Returns, for each of ``outputs`` (default
        all), its dense entries (column-major; ``zero`` where the output has no nonzero).
        ``use`` (optional) maps every value read from the work vector before it is used: a
        caller can tell a constant's uses apart (the lifted plant does)."""
        f = self.function
        wanted = range(f.n_out()) if outputs is None else outputs
        result = {i: [zero] * f.numel_out(i) for i in wanted}
        places = {i: f.sparsity_out(i).find() for i in wanted}
        w: list[Any] = [None] * max(self.work_size, 1)
        for ins in self.instructions:
            if ins.op == "OP_INPUT":
                w[ins.slot] = inputs[ins.place[0]][ins.place[1]]
            elif ins.op == "OP_OUTPUT":
                out, nz = ins.place
                if out in result:
                    value = w[ins.operands[0]]
                    result[out][places[out][nz]] = value if use is None else use(value)
            elif ins.op == "OP_CONST":
                w[ins.slot] = constant(ins.value)
            else:
                function = ops.get(ins.op)
                if function is None:
                    raise ValueError(f"{self.name}: operation {ins.op} is not supported here")
                args = [w[s] for s in ins.operands]
                w[ins.slot] = function(*(args if use is None else map(use, args)))
        return result


def operation_count(f: ca.Function) -> int:
    """The instructions of ``f``'s evaluation graph (CasADi SX): the size of the code every
    backend prints from it."""
    return int(f.n_instructions())
