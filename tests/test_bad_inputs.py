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


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_refused_outputs_are_left_untouched(env):
    """Every command refused at an existing folder leaves it byte for byte as it was (no
    marker file added either)."""
    before = {k: _snapshot(env[k]) for k in ("dataset_root", "pseudo_root")}
    for case in B.CASES:
        if case.name.endswith(("_onto_dataset", "_onto_pseudo_root")):
            code, err = B.run_case(case, env)
            assert code == 2 and "expected an empty or new folder" in err, (case.name, err)
    assert {k: _snapshot(env[k]) for k in before} == before


def test_convert_refusals_write_nothing(env):
    """A crafted .pkl runs nothing; a camera name with path parts, a bad sample_idx or
    info_version are refused before --out is even created; nothing lands outside it."""
    for case in B.CASES:
        if case.name.startswith("convert_") and case.name != "convert_onto_dataset":
            code, err = B.run_case(case, env)
            assert code == 2 and "Traceback" not in err, (case.name, err)
    assert not env["marker"].exists()
    assert not env["conv_out"].exists()
    assert not list(env["tmp"].rglob("ESCAPED"))


def test_interruptions_print_one_line_and_exit_128_plus_the_signal(monkeypatch, env, capsys):
    """Interrupted (a loop stopped between items) -> its message, 130 / 143; a bare Ctrl-C
    elsewhere -> 'interrupted', 130; no traceback."""
    import signal

    from sal_lite.errors import Interrupted
    from sal_lite.model import infer
    argv = ["predict", "--ckpt", str(env["ckpt"]), "--data", str(env["seq"])]
    for exc, code, line in ((Interrupted(signal.SIGTERM, "1 of 2 scans written; rerun"), 143,
                             "interrupted: 1 of 2 scans written; rerun"),
                            (Interrupted(signal.SIGINT, "0 of 2 scans written"), 130, "interrupted: 0 of 2 scans written"),
                            (KeyboardInterrupt(), 130, "interrupted")):
        def stop(args, exc=exc):
            raise exc
        monkeypatch.setattr(infer, "run", stop)
        assert cli.main(argv) == code
        assert capsys.readouterr().err.splitlines() == [line]


def test_refit_refusals_leave_the_checkpoint_untouched(env):
    """refit-tokens --out == --ckpt (no --overwrite) is refused and the checkpoint keeps its bytes."""
    before = env["resume"].read_bytes()
    code, err = B.run_case(next(c for c in B.CASES if c.name == "refit_out_is_ckpt"), env)
    assert code == 2 and "is the --ckpt being refitted" in err
    assert env["resume"].read_bytes() == before
