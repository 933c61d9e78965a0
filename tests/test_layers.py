"""The layers of the package, in one table: which package may import what.

Functional core, imperative shell (DESIGN.md, STYLE.md "Boundaries worth a test"): the core
packages are pure (no files, sockets, clock, sleep, threads, processes, environment); the shell
(link, runtime, flightlog, emulator, commands, cli, files, paths) does the I/O and may import the
core. The check is static: every ``import`` of every ``.py`` file under ``antx_offboard/`` is
parsed with :mod:`ast` (also the lazy ones inside functions), resolved to the package it names,
and compared with :data:`LAYERS`. For the core, the standard library is an allow-list of pure
modules (:data:`PURE_STDLIB`) and the builtins ``open``/``print``/``input``/``__import__`` are
not called. A third-party import must be listed for the package that makes it (pymavlink: only
link's and the emulator's generated ``v20.common`` codec, STYLE.md "pymavlink: wrap it").

The table is what the code imports today, as strict as that allows.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

import antx_offboard

PACKAGE = Path(antx_offboard.__file__).resolve().parent
ROOT = "antx_offboard"  # key of the package's own __init__ (``from .. import __version__``)


@dataclass(frozen=True)
class Layer:
    """One package's rules: ``core`` (pure) or shell; ``imports``: the project packages it may
    import (itself always); ``third_party``: the non-stdlib modules it may import (a dotted
    name also allows its submodules)."""

    core: bool
    imports: frozenset[str] = frozenset()
    third_party: frozenset[str] = frozenset()


def _names(text: str) -> frozenset[str]:
    return frozenset(text.split())


def _core(imports: str = "", third_party: str = "") -> Layer:
    return Layer(True, _names(imports), _names(third_party))


def _shell(imports: str = "", third_party: str = "") -> Layer:
    return Layer(False, _names(imports), _names(third_party))


#: the one table: package (or top-level module) -> what it may import
LAYERS: dict[str, Layer] = {
    # ---- core: pure, imports only core
    "errors": _core(),
    "geometry": _core(),
    "vocab": _core(),                                   # PX4/MAVLink vocabulary, stdlib only
    "params_table": _core(),                            # PX4 parameter table + wire encoding
    "state": _core("geometry"),
    "config": _core("errors"),
    "metrics": _core("geometry", "numpy scipy"),
    "excitation": _core("", "numpy scipy"),
    "model": _core("errors", "numpy scipy"),
    "sim": _core("model state geometry", "numpy"),           # allocation: model/allocation.py
    "ident": _core("errors model", "numpy scipy"),
    "control": _core("config model state geometry"),
    # ^ no numpy in control and safety: they run every tick (Controller.step p99 < 50 us)
    "safety": _core("config errors state vocab", "scipy"),
    "experiments": _core("config control errors excitation"),
    "supervisor": _core("config control experiments metrics model safety sim vocab"),
    "analysis": _core("config control experiments model sim state supervisor",
                      "numpy scipy control slycot"),
    # ---- shell: I/O; may import the core and the shell modules named
    ROOT: _shell(),
    "__main__": _shell("cli"),
    "cli": _shell(f"{ROOT} errors commands"),
    "paths": _shell(),
    "gcpolicy": _shell(),                                # the garbage collector between ticks
    "files": _shell("config errors experiments model paths", "yaml"),
    "link": _shell("errors state geometry vocab", "pymavlink.dialects.v20.common"),
    "flightlog": _shell(f"{ROOT} config errors experiments files ident link model",
                        "mcap lz4 zstandard numpy scipy matplotlib rich foxglove orjson"),
    # ^ link: the one MAVLink frame walker; model: allocation; foxglove: the live view;
    #   orjson: the writer process encodes JSON with it
    "emulator": _shell("errors files model paths params_table sim state geometry link vocab",
                       "numpy pymavlink.dialects.v20.common"),
    # ^ link: the one MAVLink framing module
    "runtime": _shell(f"{ROOT} analysis config control errors experiments files flightlog gcpolicy geometry link "
                      "metrics model params_table safety state supervisor vocab", "rich"),
    "commands": _shell(f"{ROOT} analysis config emulator errors experiments files flightlog "
                       "ident link model paths runtime", "distributed matplotlib numpy rich"),
}

CORE = frozenset(k for k, v in LAYERS.items() if v.core)

#: the standard library a core module may import: computation only
PURE_STDLIB = _names("""
    __future__ abc bisect cmath collections copy dataclasses difflib enum fractions functools
    heapq itertools math numbers operator random re statistics string struct textwrap types typing
""")

#: named in the message when a core module imports one of them (all are outside PURE_STDLIB)
IO_STDLIB = _names("""
    asyncio concurrent contextvars datetime fcntl glob importlib io json logging mmap
    multiprocessing os pathlib pickle select selectors shutil signal socket sqlite3 subprocess
    sys tempfile termios threading time urllib
""")

#: builtins that do I/O or import at run time: never called in the core
IO_BUILTINS = frozenset({"open", "print", "input", "__import__", "breakpoint"})


# --------------------------------------------------------------------------- the checker


def _key(rel: Path) -> str:
    """``control/ndi.py`` -> ``control``; ``state.py`` -> ``state``; ``__init__.py`` -> ROOT."""
    if len(rel.parts) > 1:
        return rel.parts[0]
    return ROOT if rel.stem == "__init__" else rel.stem


def _modules() -> dict[str, Path]:
    return {str(p.relative_to(PACKAGE)): p for p in sorted(PACKAGE.rglob("*.py"))}


def _top_names() -> frozenset[str]:
    """The packages and top-level modules under antx_offboard/ (resolves ``from .. import x``)."""
    return frozenset(_key(Path(r)) for r in _modules())


def imports_of(source: str, rel: str) -> list[tuple[int, str]]:
    """Every module ``source`` (the file ``antx_offboard/<rel>``) imports: (line, dotted name),
    relative imports resolved, ``from X import y`` listed as ``X.y`` when y may be a module."""
    parts = ["antx_offboard", *Path(rel).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
        here = parts
    else:
        here = parts[:-1]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source, filename=rel)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def _third_party_ok(name: str, allowed: frozenset[str]) -> bool:
    """``name`` is an allowed module or inside one (``scipy.signal`` under ``scipy``;
    ``from pymavlink.dialects.v20 import common`` is ``pymavlink.dialects.v20.common``)."""
    return any(name == a or name.startswith(a + ".") for a in allowed)


def check_source(source: str, rel: str, layers: dict[str, Layer] = LAYERS,
                 top_names: frozenset[str] | None = None) -> list[str]:
    """The layer violations of one file's source, one line each (empty: none)."""
    key = _key(Path(rel))
    if key not in layers:
        return [f"{rel}: package {key!r} is not in the layer table (add it as core or shell)"]
    layer = layers[key]
    tops = top_names if top_names is not None else _top_names()
    problems: list[str] = []
    for line, name in imports_of(source, rel):
        first = name.split(".")[0]
        where = f"{rel}:{line}: imports {name}"
        if first == "antx_offboard":
            sub = name.split(".")[1] if name.count(".") else ROOT
            target = sub if sub in tops else ROOT
            if target == key:
                continue
            if target not in layer.imports:
                kind = ("shell" if target in layers and not layers[target].core else "project")
                rule = ("a core package imports only core" if layer.core and kind == "shell"
                        else f"not in {key}'s allowed imports")
                problems.append(f"{where} ({kind} package {target!r}: {rule})")
        elif first in sys.stdlib_module_names:
            if layer.core and first not in PURE_STDLIB:
                why = "I/O, clock or process" if first in IO_STDLIB else "not in PURE_STDLIB"
                problems.append(f"{where} (stdlib {first!r} in the core: {why})")
        else:
            ok = _third_party_ok(name, layer.third_party)
            if not ok:
                problems.append(f"{where} (third-party, not in {key}'s allowed list)")
    if layer.core:
        for node in ast.walk(ast.parse(source, filename=rel)):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in IO_BUILTINS):
                problems.append(f"{rel}:{node.lineno}: calls {node.func.id}() in the core")
    return problems


def package_graph() -> dict[str, set[str]]:
    """package -> the other project packages it actually imports."""
    tops = _top_names()
    graph: dict[str, set[str]] = {}
    for rel, path in _modules().items():
        key = _key(Path(rel))
        edges = graph.setdefault(key, set())
        for _line, name in imports_of(path.read_text(encoding="utf-8"), rel):
            if name.split(".")[0] == "antx_offboard":
                sub = name.split(".")[1] if name.count(".") else ROOT
                target = sub if sub in tops else ROOT
                if target != key:
                    edges.add(target)
    return graph


# --------------------------------------------------------------------------- the tests


def test_every_file_keeps_to_its_layer() -> None:
    tops = _top_names()
    problems = [p for rel, path in _modules().items()
                for p in check_source(path.read_text(encoding="utf-8"), rel, top_names=tops)]
    assert problems == [], "\n".join(problems)


def test_the_table_covers_every_package_and_core_entries_name_only_core() -> None:
    assert _top_names() - set(LAYERS) == set()
    for key, layer in LAYERS.items():
        if layer.core:
            assert layer.imports <= CORE, (key, sorted(layer.imports - CORE))
        assert layer.imports <= set(LAYERS), (key, sorted(layer.imports - set(LAYERS)))
    # the core packages the project names (DESIGN.md, issue 12)
    assert {"model", "state", "geometry", "control", "excitation", "experiments", "safety",
            "sim", "supervisor", "ident", "analysis", "config", "vocab"} <= CORE
    assert not {"link", "runtime", "flightlog", "emulator", "commands", "cli", "files",
                "paths"} & CORE


def test_packages_import_each_other_without_cycles() -> None:
    graph = package_graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(m):] + [m]))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_pymavlink_only_in_link_and_the_emulator() -> None:
    assert {k for k, v in LAYERS.items() if any(t.startswith("pymavlink") for t in v.third_party)
            } == {"link", "emulator"}
    assert all(t == "pymavlink.dialects.v20.common" for v in LAYERS.values()
               for t in v.third_party if t.startswith("pymavlink"))


# ---- the checker catches violations (synthetic sources: a checker that passes everything
#      would pass the tests above too)

TOPS = frozenset(LAYERS) - {ROOT}


@pytest.mark.parametrize("rel, source, needle", [
    ("control/bad.py", "from ..link import codec\n", "shell package 'link'"),
    ("model/bad.py", "import antx_offboard.runtime.daemon\n", "shell package 'runtime'"),
    ("experiments/bad.py", "from ..files import load_yaml\n", "shell package 'files'"),
    ("safety/bad.py", "def f():\n    import socket\n", "stdlib 'socket' in the core: I/O"),
    ("sim/bad.py", "import time\n", "stdlib 'time'"),
    ("state.py", "from asyncio import sleep\n", "stdlib 'asyncio'"),
    ("analysis/bad.py", "from pathlib import Path\n", "stdlib 'pathlib'"),
    ("excitation/bad.py", "import subprocess\n", "stdlib 'subprocess'"),
    ("ident/bad.py", "import yaml\n", "third-party"),
    ("safety/bad.py", "import numpy as np\n", "third-party"),
    ("experiments/bad.py", "def f(p):\n    return open(p).read()\n", "calls open()"),
    ("control/bad.py", "print('x')\n", "calls print()"),
    ("control/bad.py", "from ..supervisor import policy\n", "not in control's allowed imports"),
    ("flightlog/bad.py", "from pymavlink import mavutil\n", "third-party"),
    ("link/bad.py", "from pymavlink import mavutil\n", "third-party"),
    ("newpkg/bad.py", "import math\n", "not in the layer table"),
])
def test_the_checker_reports_a_violation(rel: str, source: str, needle: str) -> None:
    problems = check_source(source, rel, top_names=TOPS)
    assert len(problems) == 1 and needle in problems[0], problems


@pytest.mark.parametrize("rel, source", [
    ("control/ok.py", ("from __future__ import annotations\nimport math\n"
                       "from ..model import Model\nfrom . import kinematics\n")),
    ("link/ok.py", "import socket, asyncio\nfrom pymavlink.dialects.v20 import common as mav\n"),
    ("emulator/ok.py", "import pymavlink.dialects.v20.common\n"),
    ("commands/ok.py", "from .. import __version__\nfrom ..files import load_config\n"),
    ("analysis/ok.py", "import numpy as np\nfrom scipy import signal\nimport control as ct\n"),
])
def test_the_checker_passes_allowed_imports(rel: str, source: str) -> None:
    assert check_source(source, rel, top_names=TOPS) == []
