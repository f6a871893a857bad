"""The layer rules of DESIGN.md, checked on the source: models and control laws never reach into
worlds, scenarios or the command line."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "liveteach"

NUMERICS_AND_MODELS = ["phase", "gaussian", "quadratic", "gmm", "partial", "partial_estep", "hmm",
                       "hmm_numerics", "datasets", "guard", "convergence", "validation"]
CONTROL_LAWS = ["authority", "coupling", "observer", "transition", "safety"]
FORBIDDEN_FOR_MODELS = ("mujoco", "liveteach.sim", "liveteach.scenarios", "liveteach.cli",
                        "liveteach.commands", "liveteach.learner", "liveteach.runtime")


def _imports(module: str) -> set[str]:
    path = SRC / f"{module}.py"
    if not path.exists():
        pytest.skip(f"{module}.py not present")
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against the package
                base = "liveteach" + ("." + base if base else "")
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("module", NUMERICS_AND_MODELS)
def test_models_do_not_import_worlds(module):
    bad = [n for n in _imports(module) if n.startswith(FORBIDDEN_FOR_MODELS)]
    assert not bad, f"{module} imports {bad}"


@pytest.mark.parametrize("module", CONTROL_LAWS)
def test_control_laws_take_arrays(module):
    allowed = ("numpy", "math", "__future__", "dataclasses", "typing", "liveteach.transition",
               "liveteach.transition.damped_pinv", "liveteach.authority",  # (laws of one layer)
               "liveteach.validation")
    bad = [n for n in _imports(module) if not n.startswith(allowed)]
    assert not bad, f"{module} imports {bad}"


#: modules held to a closer list than their layer's (names and what they import under them)
EXACT_IMPORTS = {"guard": ("__future__", "typing", "numpy", "liveteach.partial",
                           "liveteach.phase"),
                 "safety": ("__future__", "math", "numpy", "liveteach.authority"),
                 # numerics every layer may use: the standard library and numpy only
                 "convergence": ("__future__", "math"),
                 "validation": ("__future__", "math", "numbers", "numpy"),
                 # run as a script by its own child process: the standard library only
                 "file_writer": ("__future__", "itertools", "os", "select", "signal", "struct",
                                 "subprocess", "sys", "threading", "collections", "pathlib",
                                 "typing", "fcntl", "ctypes")}


@pytest.mark.parametrize("module", sorted(EXACT_IMPORTS))
def test_modules_import_only_their_list(module):
    allowed = EXACT_IMPORTS[module]
    bad = [n for n in _imports(module) if not any(n == a or n.startswith(a + ".")
                                                 for a in allowed)]
    assert not bad, f"{module} imports {bad}"


def test_import_liveteach_does_not_load_mujoco():
    code = "import sys, liveteach; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_import_liveteach_does_not_load_the_writer_process_module():
    """The models import ``liveteach.io``; its writes import ``liveteach.file_writer`` (subprocess,
    signal, fcntl, ctypes) at the first write, not with ``import liveteach`` (numpy itself imports
    subprocess, so the test looks for our module)."""
    code = "import sys, liveteach; print('liveteach.file_writer' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_io_atomic_write_buffers_still_writes(tmp_path):
    """``liveteach.io.atomic_write_buffers`` stays a name of ``io`` and loads the writer module
    only when it writes."""
    path = tmp_path / "f.bin"
    code = ("import sys; from liveteach.io import atomic_write_buffers as w; "
            "print('liveteach.file_writer' in sys.modules); "
            f"w({str(path)!r}, [b'ab', bytearray(b'c')]); "
            "print('liveteach.file_writer' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]
    assert path.read_bytes() == b"abc"
