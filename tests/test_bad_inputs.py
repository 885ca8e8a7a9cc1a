"""Bad inputs through the CLI (``tests/bad_inputs.py``): one ``error:`` line naming the file
or option, exit code 2, no traceback; crafted checkpoints never run; ``docs/bad_inputs.md``
is what the code prints; ``--debug`` and genuine bugs keep their traceback."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import bad_inputs as B  # noqa: E402

from sal_lite import cli  # noqa: E402

pytestmark = pytest.mark.skipif(not (B.SAMPLE / "velodyne").is_dir() or not B.CKPT.is_file(),
                                reason="needs data_samples/kitti and the shipped checkpoint")


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    return B.make_env(tmp_path_factory.mktemp("bad"))


@pytest.mark.parametrize("case", B.CASES, ids=[c.name for c in B.CASES])
def test_bad_input_gives_one_error_line(case, env, one_torch_thread):
    if case.absent and importlib.util.find_spec(case.absent) is not None:
        pytest.skip(f"{case.absent} is installed")
    code, err = B.run_case(case, env)
    lines = B.error_lines(err)
    assert code == case.code, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    missing = [w for w in case.words if w not in lines[0]]
    assert not missing, (missing, lines[0])


def test_crafted_checkpoint_never_runs(env, tmp_path):
    """The payload is real (an unsafe load creates the marker), and none of predict,
    prompt --ckpt, prompt --clip-checkpoint, train --resume creates it."""
    import torch
    marker = tmp_path / "control"
    torch.save({"x": B.Payload(marker)}, tmp_path / "control.pt")
    torch.load(tmp_path / "control.pt", weights_only=False)
    assert marker.exists()
    for name in ("crafted_predict", "crafted_prompt", "crafted_clip", "crafted_resume"):
        code, err = B.run_case(next(c for c in B.CASES if c.name == name), env)
        assert code == 2 and "refused" in err
    assert not env["marker"].exists()


def test_docs_table_is_what_the_code_prints(env, one_torch_thread):
    """docs/bad_inputs.md (regenerate: python tests/bad_inputs.py) lists every case with the
    message printed now."""
    assert B.DOC.is_file(), "run: python tests/bad_inputs.py"
    assert B.table(env) in B.DOC.read_text(), "docs/bad_inputs.md is stale: run python tests/bad_inputs.py"
    assert len(B.CASES) >= 100


def test_debug_flag_and_env_show_the_traceback(env, monkeypatch):
    case = next(c for c in B.CASES if c.name == "missing_ckpt")
    with pytest.raises(FileNotFoundError, match="none.pt"):
        cli.main(["--debug", *case.args(env)])
    with pytest.raises(FileNotFoundError, match="none.pt"):
        cli.main([*case.args(env), "--debug"])
    monkeypatch.setenv("SAL_DEBUG", "1")
    with pytest.raises(FileNotFoundError, match="none.pt"):
        cli.main(case.args(env))


def test_a_bug_keeps_its_traceback(monkeypatch, env):
    """Exceptions that are not user errors (a bug, torch internals) propagate."""
    from sal_lite.model import infer

    def boom(args):
        raise AssertionError("a genuine bug")
    monkeypatch.setattr(infer, "run", boom)
    with pytest.raises(AssertionError, match="genuine bug"):
        cli.main(["predict", "--ckpt", str(env["ckpt"]), "--data", str(env["seq"])])


def test_subprocess_prints_one_line_and_exits_2(env):
    """The real entry point ``python -m sal_lite``: stderr is exactly one line."""
    case = next(c for c in B.CASES if c.name == "crafted_predict")
    r = subprocess.run([sys.executable, "-m", "sal_lite", *case.args(env)], capture_output=True, text=True,
                       cwd=B.ROOT, env=os.environ | {"OMP_NUM_THREADS": "1"}, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("error: ") and "crafted.pt" in r.stderr
    assert not env["marker"].exists()
