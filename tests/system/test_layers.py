"""The layering is a checked graph: every import of every ripcli module, read from its source.

ripcli's modules are listed with ``pkgutil.walk_packages`` and each one's imports read with ``ast``:
module-level and deferred (function-local) imports alike, ``import x`` and ``from x import y``,
``TYPE_CHECKING`` blocks, ``importlib.import_module("...")`` with a literal name, and attribute uses
of an imported ripcli module (``gmm._floor`` is an import of ``_floor``). Three rules hold:

(a) layers point down: core < gmm < model < simulate < {reproduce, recognise} < characterise < compare
    < io < api < cli. A module imports its own layer freely and ``ripcli.errors`` from anywhere;
    reproduce and recognise are siblings and import neither each other. ``ripcli/__init__`` is the
    front door (lazy public names): it may name any layer, and the layers take only its dunders
    (``__version__``) from it. ``ripcli.__main__`` is the shell's.
(b) third-party packages by layer: below io numpy, scipy and the stdlib only; io adds the log
    formats' libraries and matplotlib (``ripcli.io.figures`` only); api adds distributed/dask
    (``ripcli.api.fleet`` only); cli adds click and rich.
(c) no module imports another module's private ``_name``, and a private module ``_x.py`` of a
    subpackage is imported by that subpackage only.

Each rule's assertion lists every offender. A fresh interpreter then checks what the static graph
cannot see: importing every module below the shell loads no click, rich or matplotlib.
"""

from __future__ import annotations

import ast
import importlib.util
import pkgutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import ripcli

# rank of each layer: a module may import a layer of lower rank (and its own layer)
RANK = {"core": 0, "gmm": 1, "model": 2, "simulate": 3, "reproduce": 4, "recognise": 4, "characterise": 5,
        "compare": 6, "io": 7, "api": 8, "cli": 9}
FRONT_DOOR = "ripcli"
ERRORS = "ripcli.errors"

SCIENCE = ("numpy", "scipy")
IO_LIBRARIES = ("mcap", "mcap_protobuf", "google.protobuf", "foxglove_schemas_protobuf", "rosbags", "zstandard",
                "lz4")
# third-party packages a layer may import (the stdlib is always allowed)
THIRD_PARTY = {
    **{layer: SCIENCE for layer in ("core", "gmm", "model", "simulate", "reproduce", "recognise", "characterise",
                                    "compare")},
    "io": (*SCIENCE, *IO_LIBRARIES),
    "api": SCIENCE,
    "cli": (*SCIENCE, "click", "rich"),
    "errors": (),
    "front door": (),
}
# third-party packages that one module of a layer may import, and no other module
ONE_MODULE = {"matplotlib": "ripcli.io.figures", "distributed": "ripcli.api.fleet", "dask": "ripcli.api.fleet",
              "websockets": "ripcli.io.live"}

SHELL_ONLY = ("click", "rich", "matplotlib")


def ripcli_modules() -> list[str]:
    """Every module of the package, the front door included, by its dotted name."""
    return sorted({FRONT_DOOR, *(info.name for info in pkgutil.walk_packages(ripcli.__path__, f"{FRONT_DOOR}."))})


MODULES = ripcli_modules()
KNOWN = set(MODULES)


def layer_of(module: str) -> str:
    if module == FRONT_DOOR:
        return "front door"
    if module == ERRORS:
        return "errors"
    if module == "ripcli.__main__":
        return "cli"
    return module.split(".")[1]


def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


@dataclass(frozen=True)
class Import:
    """One import in ``importer`` (at ``line``): of the module ``target``, taking ``names`` from it
    (empty for ``import target``)."""

    importer: str
    line: int
    target: str
    names: tuple[str, ...] = ()
    attribute: bool = False  # an attribute use of an imported module, not an import statement

    def where(self) -> str:
        return f"{self.importer}:{self.line}"


def package_of(module: str) -> str:
    origin = importlib.util.find_spec(module).origin
    return module if Path(origin).name == "__init__.py" else module.rpartition(".")[0]


def absolute(module: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = package_of(module).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def longest_module(dotted: str) -> tuple[str, list[str]]:
    """The longest prefix of ``dotted`` that is a ripcli module, and the attribute path after it."""
    parts = dotted.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in KNOWN:
            return ".".join(parts[:end]), parts[end:]
    return "", parts


def dotted_name(node: ast.expr) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = dotted_name(node.value)
        return None if base is None else f"{base}.{node.attr}"
    return None


def imports_of(module: str, source: str | None = None) -> list[Import]:
    """Every import in ``module``'s source (or in ``source`` as if it were ``module``'s), wherever it
    stands in the file."""
    if source is None:
        source = Path(importlib.util.find_spec(module).origin).read_text()
    tree = ast.parse(source)
    found: list[Import] = []
    bound: dict[str, str] = {}  # a local name -> the ripcli module it is bound to
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append(Import(module, node.lineno, alias.name))
                if alias.name.split(".")[0] == FRONT_DOOR:
                    if alias.asname:
                        bound[alias.asname] = alias.name
                    else:
                        bound[FRONT_DOOR] = FRONT_DOOR
        elif isinstance(node, ast.ImportFrom):
            source = absolute(module, node)
            if source == "__future__":
                continue
            plain = []
            for alias in node.names:
                submodule = f"{source}.{alias.name}"
                if submodule in KNOWN:
                    found.append(Import(module, node.lineno, submodule))
                    bound[alias.asname or alias.name] = submodule
                else:
                    plain.append(alias.name)
            if plain:
                found.append(Import(module, node.lineno, source, tuple(plain)))
        elif (isinstance(node, ast.Call) and dotted_name(node.func) in ("importlib.import_module", "import_module")
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            found.append(Import(module, node.lineno, node.args[0].value))
    # attribute uses of bound ripcli modules: ``mcap_io._reader`` takes ``_reader`` from ripcli.io.mcap
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and not isinstance(getattr(node, "ctx", None), ast.Del):
            name = dotted_name(node)
            if name is None or name.split(".")[0] not in bound:
                continue
            head, _, rest = name.partition(".")
            target, attributes = longest_module(f"{bound[head]}.{rest}")
            if target and attributes and target != module:
                found.append(Import(module, node.lineno, target, (attributes[0],), attribute=True))
    return found


GRAPH = {module: imports_of(module) for module in MODULES}


def internal(edge: Import) -> bool:
    return edge.target.split(".")[0] == FRONT_DOOR


def statements(module: str) -> list[Import]:
    return [edge for edge in GRAPH[module] if not edge.attribute]


def test_every_module_has_a_layer() -> None:
    unplaced = [module for module in MODULES if layer_of(module) not in (*RANK, "errors", "front door")]
    assert not unplaced, f"modules outside every layer (add them to a subpackage or to RANK): {unplaced}"
    assert {"ripcli.core", "ripcli.gmm", "ripcli.model", "ripcli.io.mcap", "ripcli.cli"} <= KNOWN


def test_every_internal_import_names_a_module_that_exists() -> None:
    missing = [f"{edge.where()} imports {edge.target}" for edges in GRAPH.values() for edge in edges
               if internal(edge) and edge.target not in KNOWN]
    assert not missing, "imports of modules that do not exist:\n" + "\n".join(missing)


def test_layers_point_down() -> None:
    offenders = []
    for module in MODULES:
        mine = layer_of(module)
        for edge in statements(module):
            if not internal(edge) or edge.target not in KNOWN or edge.target == module:
                continue
            theirs = layer_of(edge.target)
            if mine == "front door" or theirs == "errors" or theirs == mine:
                continue
            if mine == "errors":
                offenders.append(f"{edge.where()} imports {edge.target}: ripcli.errors imports no ripcli module")
            elif theirs == "front door":
                taken = [name for name in edge.names if not (name.startswith("__") and name.endswith("__"))]
                if taken or not edge.names:
                    offenders.append(f"{edge.where()} ({mine}) takes {taken or 'ripcli'} from the front door: "
                                     "import them from their subpackage")
            elif RANK[theirs] >= RANK[mine]:
                offenders.append(f"{edge.where()} ({mine}) imports {edge.target} ({theirs})")
    assert not offenders, "imports that point up or sideways:\n" + "\n".join(offenders)


def allowed_third_party(module: str, name: str) -> bool:
    def within(package: str) -> bool:
        return name == package or name.startswith(f"{package}.")

    for package, owner in ONE_MODULE.items():
        if within(package):
            return module == owner
    return any(within(package) for package in THIRD_PARTY[layer_of(module)])


def test_each_layer_imports_only_its_third_party_packages() -> None:
    offenders = []
    for module in MODULES:
        for edge in statements(module):
            top = edge.target.split(".")[0]
            if internal(edge) or not top or top in sys.stdlib_module_names:
                continue
            if not allowed_third_party(module, edge.target):
                offenders.append(f"{edge.where()} ({layer_of(module)}) imports {edge.target}")
    assert not offenders, "third-party imports outside their layer:\n" + "\n".join(offenders)


def private_module_owner(target: str) -> str | None:
    """The package that owns ``target`` if a component of it is a private module, else None."""
    parts = target.split(".")
    for i, part in enumerate(parts[1:], start=1):
        if is_private(part):
            return ".".join(parts[:i])
    return None


def test_no_module_imports_another_modules_private_names() -> None:
    offenders: dict[tuple[str, str, str], str] = {}  # the first use of each (module, target, name)
    for module, edges in GRAPH.items():
        for edge in edges:
            if not internal(edge) or edge.target == module:
                continue
            owner = private_module_owner(edge.target)
            if owner is not None and not (module == owner or module.startswith(f"{owner}.")):
                offenders.setdefault((module, edge.target, ""),
                                     f"{edge.where()} imports the private module {edge.target} (only {owner} may)")
            for name in edge.names:
                if is_private(name):
                    offenders.setdefault((module, edge.target, name), f"{edge.where()} takes {name} from {edge.target}")
    assert not offenders, ("private names imported from another module:\n"
                           + "\n".join(sorted(offenders.values())))


READER_CASE = """
from typing import TYPE_CHECKING
import ripcli.gmm
from ripcli.io import mcap as mcap_io
from ripcli.core.frames import _hidden, public
from . import units
from .arrays import FloatArray
if TYPE_CHECKING:
    from ripcli.cli.common import State

def deferred():
    import importlib
    from ripcli import reproduce, __version__
    importlib.import_module("ripcli.api.fleet")
    import distributed.comm
    return mcap_io._reader, ripcli.gmm.GaussianMixture
"""


def test_the_reader_sees_every_kind_of_import() -> None:
    edges = {(edge.line, edge.target, edge.names, edge.attribute)
             for edge in imports_of("ripcli.core.demonstration", READER_CASE)}
    assert edges == {
        (2, "typing", ("TYPE_CHECKING",), False),
        (3, "ripcli.gmm", (), False),
        (4, "ripcli.io.mcap", (), False),
        (5, "ripcli.core.frames", ("_hidden", "public"), False),
        (6, "ripcli.core.units", (), False),
        (7, "ripcli.core.arrays", ("FloatArray",), False),
        (9, "ripcli.cli.common", ("State",), False),
        (12, "importlib", (), False),
        (13, "ripcli.reproduce", (), False),
        (13, "ripcli", ("__version__",), False),
        (14, "ripcli.api.fleet", (), False),
        (15, "distributed.comm", (), False),
        (16, "ripcli.io.mcap", ("_reader",), True),
        (16, "ripcli.gmm", ("GaussianMixture",), True),
    }


def test_nothing_below_the_shell_loads_click_rich_or_matplotlib() -> None:
    below = [module for module in MODULES if layer_of(module) not in ("cli", "front door")]
    code = (
        "import importlib, sys\n"
        f"for name in {below!r}:\n"
        "    importlib.import_module(name)\n"
        f"print(','.join(sorted(m for m in {SHELL_ONLY!r} if m in sys.modules)))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == ""


def design_table() -> dict[str, tuple[int, set[str]]]:
    """docs/design.md's layer table: layer -> (rank, the third-party packages it names)."""
    text = (Path(__file__).resolve().parents[2] / "docs" / "design.md").read_text(encoding="utf-8")
    start = text.index("| rank | layer |")
    rows = {}
    for line in text[start:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        rank, layers, packages = (cell.strip() for cell in line.strip("|").split("|"))
        names = {word.strip() for part in packages.split(";") for word in part.split(" in ")[0].split(",")}
        for layer in layers.split(","):
            rows[layer.strip()] = (int(rank), names - {""})
    return rows


def test_the_design_documents_layer_table_is_this_graph() -> None:
    table = design_table()
    assert {layer: rank for layer, (rank, _) in table.items()} == RANK
    for layer, (_, packages) in table.items():
        one_module = {name for name, home in ONE_MODULE.items() if layer_of(home) == layer}
        assert packages == set(THIRD_PARTY[layer]) | one_module, layer
