"""C export of the adaptive NN-MPC step for embedded targets (``flexmpc export-c``)."""

from __future__ import annotations

from flexmpc.codegen.build import CFLAGS, CompiledStep, compile_step, find_compiler
from flexmpc.codegen.c_step import CSource, check_exportable, generate_c, write_c

__all__ = [
    "CSource",
    "generate_c",
    "write_c",
    "check_exportable",
    "compile_step",
    "find_compiler",
    "CompiledStep",
    "CFLAGS",
]
