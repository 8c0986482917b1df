"""The master package keeps its rooms apart: inside cosim/master imports only go down the
order ARCHITECTURE.md gives, no module is over 600 lines, and the old module paths
(cosim.recorder, cosim.tickloop) are the new modules' objects, not copies."""
import ast
from pathlib import Path

import cosim.master as master
from cosim.master import observers, tickloop

MASTER = Path(master.__file__).parent
#: top to bottom: a module may import only modules after it
ORDER = ["system", "execution", "nonfinite", "result", "algorithm", "graph", "structure", "events",
         "observers", "tickloop"]


def _imports(path: Path) -> set[str]:
    """Sibling modules of cosim/master imported by ``path`` (relative or absolute, any depth)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level == 1:
                names = [mod] if mod else [a.name for a in node.names]
            elif node.level == 0 and mod.startswith("cosim.master."):
                names = [mod.split(".")[2]]
            else:
                continue
            out |= {n.split(".")[0] for n in names}
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[2] for a in node.names if a.name.startswith("cosim.master.")}
    return out


def test_every_module_is_in_the_order_and_imports_only_down():
    modules = {p.stem for p in MASTER.glob("*.py")} - {"__init__"}
    assert modules == set(ORDER)
    for name in ORDER:
        below = set(ORDER[ORDER.index(name) + 1:])
        up = _imports(MASTER / f"{name}.py") - below
        assert not up, f"cosim/master/{name}.py imports {sorted(up)}, not below it in {ORDER}"


def test_no_module_of_the_master_is_over_600_lines():
    for p in MASTER.glob("*.py"):
        n = len(p.read_text().splitlines())
        assert n <= 600, f"{p.name}: {n} lines"


def test_old_paths_are_the_moved_modules():
    import cosim.recorder
    import cosim.tickloop

    assert cosim.recorder.Recorder is observers.Recorder and cosim.recorder.read_csv is observers.read_csv
    assert cosim.tickloop.bind is tickloop.bind and cosim.tickloop.TickSpec is tickloop.TickSpec
    assert master.System.__module__ == "cosim.master.system"
