"""The layers, checked on the source tree (``docs/architecture.md``): each folder of
``src/liveteach`` imports only the folders below it, and ``import liveteach`` loads neither MuJoCo
nor the writer-process module."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "liveteach"

#: The layers from the bottom up. A module may import its own layer and the layers before it.
#: ``devices`` is the hardware seam (state types and protocols, no MuJoCo) and the person's input
#: devices (``devices/hands.py``).
LAYERS = ("numerics", "models", "control", "learning", "storage", "devices", "runtime", "sim",
          "plots", "scenarios", "sweeps", "cli")

#: What each layer may import from outside the package (the standard library is always allowed).
#: MuJoCo only in the worlds and what drives them; matplotlib only where figures are drawn.
THIRD_PARTY = {"numerics": {"numpy", "scipy"}, "models": {"numpy", "scipy"},
               "control": {"numpy"}, "learning": {"numpy"}, "storage": {"numpy"},
               # the hardware drivers only inside the adapters (optional extras)
               "devices": {"numpy", "pyspacemouse", "pyOpenHaptics"}, "runtime": {"numpy"},
               "sim": {"numpy", "mujoco"}, "plots": {"numpy", "matplotlib"},
               "scenarios": {"numpy", "scipy", "mujoco", "matplotlib", "tqdm"},
               "sweeps": {"numpy", "pyarrow", "distributed", "dask", "optuna", "tqdm", "tomli",
                          "threadpoolctl"},
               "cli": {"numpy"}}

STDLIB = set(sys.stdlib_module_names)


def _layer_of(path: Path) -> str:
    rel = path.relative_to(SRC)
    return rel.parts[0].removesuffix(".py")


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if p.name != "__init__.py" or p.parent != SRC)


def _import_nodes(path: Path):
    """(absolute name, inside a function) for everything ``path`` imports."""
    rel = path.relative_to(SRC.parent).with_suffix("")
    package = list(rel.parts[:-1])
    out = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            lazy = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                out.extend((a.name, in_function) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package[:len(package) - (child.level - 1)]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module
                if mod == "liveteach":  # from liveteach import x: a module or a name of ours
                    out.extend((f"liveteach.{a.name}", in_function) for a in child.names)
                else:
                    out.append((mod, in_function))
            visit(child, lazy)

    visit(ast.parse(path.read_text()), False)
    return out


def _imports(path: Path) -> set[str]:
    """Absolute names of everything ``path`` imports (relative imports resolved)."""
    return {name for name, _ in _import_nodes(path)}


#: The one kind of call upward: a model's ``save``/``load`` are thin calls into storage, imported
#: inside the method (so a model module never loads storage, and ``import liveteach`` does not).
LAZY_UPWARD = {"models/fitted.py": {"liveteach.storage.models"}}


def test_every_module_lives_in_a_layer():
    stray = [str(p.relative_to(SRC)) for p in _modules() if _layer_of(p) not in LAYERS]
    assert not stray, f"modules outside the layer folders: {stray}; put each in a layer"


def test_the_tree_is_the_layers():
    """Every layer is a folder, and every folder of the package is a layer (``data`` holds the
    bundled demonstrations)."""
    folders = {p.name for p in SRC.iterdir() if p.is_dir() and not p.name.startswith("__")}
    assert folders - {"data"} == set(LAYERS)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_layers_import_only_layers_below(path):
    layer = _layer_of(path)
    rank = LAYERS.index(layer)
    lazy_ok = LAZY_UPWARD.get(str(path.relative_to(SRC)), set())
    bad = []
    for name, in_function in _import_nodes(path):
        if in_function and name in lazy_ok:
            continue
        top = name.split(".")[0]
        if top == "liveteach":
            parts = name.split(".")
            if len(parts) == 1:
                bad.append(name)          # the package itself: reaches its public names
                continue
            target = parts[1]
            if target not in LAYERS or LAYERS.index(target) > rank:
                bad.append(name)
        elif top not in STDLIB and top not in THIRD_PARTY[layer]:
            bad.append(name)
    assert not bad, (f"{path.relative_to(SRC)} (layer {layer!r}) imports {sorted(bad)}; a layer "
                     f"imports only {LAYERS[:rank + 1]} and {sorted(THIRD_PARTY[layer])}")


def _scenario_unit(path: Path) -> str:
    """The experiment a module of ``scenarios/`` belongs to: its file's stem, or its package."""
    return path.relative_to(SRC / "scenarios").parts[0].removesuffix(".py")


def test_no_scenario_imports_another():
    """What two experiments share lives below them (runtime, sim) or inside one experiment's
    package (peg-in-hole's faults and resume; the arm experiments' shared teaching), never in
    another experiment."""
    scenarios = SRC / "scenarios"
    units = {_scenario_unit(p) for p in scenarios.rglob("*.py")} - {"__init__"}
    assert {"peg_in_hole", "arm"} <= units
    for path in scenarios.rglob("*.py"):
        own = _scenario_unit(path)
        others = {f"liveteach.scenarios.{u}" for u in units if u != own}
        bad = sorted(n for n in _imports(path) if any(n == o or n.startswith(o + ".")
                                                       for o in others))
        assert not bad, f"{path.relative_to(SRC)} imports {bad}"


#: modules held to a closer list than their layer's (what they import from the package)
EXACT_IMPORTS = {"learning/guard.py": ("liveteach.models.partial", "liveteach.numerics.phase"),
                 # pure data: the standard library only
                 "models/tlx.py": (),
                 "control/safety.py": ("liveteach.control.authority",),
                 # numerics every layer may use: the standard library and numpy only
                 "numerics/convergence.py": (),
                 "numerics/validation.py": (),
                 # run as a script by its own child process: the standard library only
                 "storage/writer_process.py": ()}


@pytest.mark.parametrize("module", sorted(EXACT_IMPORTS))
def test_modules_import_only_their_list(module):
    allowed = EXACT_IMPORTS[module]
    ours = [n for n in _imports(SRC / module) if n.startswith("liveteach")]
    bad = [n for n in ours if not any(n == a or n.startswith(a + ".") for a in allowed)]
    assert not bad, f"{module} imports {bad}"
    if module == "storage/writer_process.py":
        other = [n for n in _imports(SRC / module) if n.split(".")[0] not in STDLIB]
        assert not other, f"{module} runs with the standard library only, imports {other}"


def test_the_check_sees_a_bad_import(tmp_path, monkeypatch):
    """The rule catches a model that imports a world (a planted file, not the tree)."""
    bad = tmp_path / "liveteach" / "models" / "bad.py"
    bad.parent.mkdir(parents=True)
    bad.write_text("from liveteach.sim.rig import TeleopRig\nimport mujoco\n"
                   "def save(m):\n    from liveteach.storage.models import save_model\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path / "liveteach")
    with pytest.raises(AssertionError, match="liveteach.sim.rig") as e:
        test_layers_import_only_layers_below(bad)
    assert "mujoco" in str(e.value)
    assert "liveteach.storage.models" in str(e.value)  # lazily allowed only where listed


def _loaded_after_import(module: str) -> bool:
    code = f"import sys, liveteach; print({module!r} in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip() == "True"


def test_import_liveteach_does_not_load_mujoco():
    assert not _loaded_after_import("mujoco")


def test_import_liveteach_does_not_load_the_writer_process_module():
    """The models' files go through ``liveteach.storage``; its writes import the writer-process
    module (subprocess, signal, fcntl, ctypes) at the first write, not with ``import liveteach``
    (numpy itself imports subprocess, so the test looks for our module)."""
    assert not _loaded_after_import("liveteach.storage.writer_process")


def test_atomic_write_buffers_loads_the_writer_only_when_it_writes(tmp_path):
    path = tmp_path / "f.bin"
    code = ("import sys; from liveteach.storage.files import atomic_write_buffers as w; "
            "print('liveteach.storage.writer_process' in sys.modules); "
            f"w({str(path)!r}, [b'ab', bytearray(b'c')]); "
            "print('liveteach.storage.writer_process' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]
    assert path.read_bytes() == b"abc"
