"""The ``--json`` stdout guard: what native code prints goes to stderr, the JSON to stdout."""

import json
import os

import numpy as np

from bagreg.methods import get_method
from bagreg.stdio import stdout_to_stderr


def test_native_and_python_prints_go_to_stderr(capfd):
    with stdout_to_stderr():
        print("from python")
        os.write(1, b"from the descriptor\n")
    print('{"ok": true}')
    out, err = capfd.readouterr()
    assert json.loads(out) == {"ok": True}
    assert "from python" in err and "from the descriptor" in err


def test_100_fpfh_registrations_each_print_clean_json(capfd):
    """The review's acceptance check, in one process through the CLI's guard: 100 FGR and
    RANSAC registrations of tiny, unrelated clouds (most fail to match, and Open3D warns on
    descriptor 1), each followed by its JSON: stdout holds exactly the 100 documents."""
    rng = np.random.default_rng(0)
    methods = {"fgr": get_method("fgr"), "ransac": get_method("ransac", max_iterations=200)}
    for i in range(100):
        name = "fgr" if i % 2 else "ransac"
        src = rng.normal(size=(int(rng.integers(4, 40)), 3))
        tmpl = rng.uniform(size=(int(rng.integers(4, 40)), 3))
        with stdout_to_stderr(quiet_open3d=i % 4 < 2):  # half of them with Open3D's warnings on
            res = methods[name].register(src, tmpl)
        print(json.dumps(res.to_json()), flush=True)
    out, err = capfd.readouterr()
    lines = out.splitlines()
    assert len(lines) == 100
    assert [json.loads(ln)["method"] for ln in lines] == ["ransac", "fgr"] * 50
    assert "Open3D WARNING" in err  # the warnings were printed: on stderr


def test_a_quiet_block_imports_open3d_only_when_used_and_quiets_it_then():
    """Importing Open3D costs ~1 s; a command that never uses it (cartons alone) does not
    pay it for the quiet block, and Open3D imported inside one is at errors-only verbosity
    until the block ends, then at its own default again (Info). (In a fresh process: this one
    may have imported Open3D already.)"""
    import subprocess
    import sys

    code = """
import sys
from bagreg.stdio import import_open3d, stdout_to_stderr
with stdout_to_stderr(quiet_open3d=True):
    pass
print("imported" if "open3d" in sys.modules else "not imported")
with stdout_to_stderr(quiet_open3d=True):
    o3d = import_open3d()
    inside = o3d.utility.get_verbosity_level()
after = o3d.utility.get_verbosity_level()
print(inside == o3d.utility.VerbosityLevel.Error, after == o3d.utility.VerbosityLevel.Info)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["not", "imported", "True", "True"]
