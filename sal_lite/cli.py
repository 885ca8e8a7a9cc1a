"""Command line: ``python -m sal_lite <command> [options]`` (``--help`` on each).

Each command is a thin wrapper over the library function the notebooks call. A
command's module is imported only when that command runs, so ``--help`` is fast.
A command module defines ``add_arguments(parser)`` and ``run(args) -> int``.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from .errors import USER_ERRORS, Interrupted

#: command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("sal_lite.commands.demo", "the end-to-end demo on the shipped samples (writes a short report)"),
    "reproduce": ("sal_lite.commands.reproduce", "regenerate every table of notebook 08 from scratch"),
    "report": ("sal_lite.commands.report", "the paper's claims judged on the shipped results (--markdown: the README's table)"),
    "synth": ("sal_lite.data.synth.cli", "generate synthetic SemanticKITTI-layout scans"),
    "tour": ("sal_lite.commands.tour", "render the data-tour figures of one scan"),
    "convert": ("sal_lite.data.convert", "convert nuScenes (devkit dataroot or toolbox info .pkl) to the project's multi-camera layout"),
    "train-clip": ("sal_lite.tokens.train", "train the offline LiteCLIP image/text encoder on captioned synthetic crops"),
    "train-sam": ("sal_lite.masks.litesam_train", "train the offline LiteSAM promptable segmenter on synthetic 2D masks"),
    "pseudo-label": ("sal_lite.lidar.runner", "run the SAL pseudo-label engine over a dataset (resumable, sharded)"),
    "evaluate": ("sal_lite.evaluate.cli", "panoptic quality (PQ/SQ/RQ/PQ†/mIoU) of prediction .label files"),
    "train": ("sal_lite.model.train", "train the SAL zero-shot model on pseudo or GT labels"),
    "refit-tokens": ("sal_lite.model.token_refit", "refit a trained model's CLIP-token head to its own queries (ours; segments unchanged)"),
    "predict": ("sal_lite.model.infer", "run a trained SAL model; writes instance ids + tokens (pseudo-label format)"),
    "prompt": ("sal_lite.commands.prompt", "any-text query of a scan's instances (bird's-eye view + camera figure), background prompt 'other'"),
    "table1": ("sal_lite.commands.table1", "paper Table 1 (partial labels, FrankenFrustum) + the Table 3 probe on the sample"),
    "table2": ("sal_lite.commands.table2", "paper Table 2 (number of queries, amount of data) on the classroom recipe"),
    "probe": ("sal_lite.commands.probe", "linear probe of SAL checkpoints (paper Table 3)"),
    "bench": ("sal_lite.bench", "benchmarks (ratios against a baseline in the same process)"),
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sal_lite",
        description="sal_lite — a runnable reproduction of SAL: Segment Anything in Lidar.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="commands:\n" + "\n".join(f"  {k:<14} {v[1]}" for k, v in COMMANDS.items())
        + "\n\nRun 'python -m sal_lite COMMAND --help' for a command's options.")
    p.add_argument("command", choices=sorted(COMMANDS), metavar="COMMAND")
    return p


def split_debug(argv: list[str]) -> tuple[list[str], bool]:
    """(argv without ``--debug`` flags before a ``--``, whether one was given or SAL_DEBUG=1)."""
    end = argv.index("--") if "--" in argv else len(argv)
    rest = [a for a in argv[:end] if a != "--debug"] + argv[end:]
    return rest, len(rest) != len(argv) or os.environ.get("SAL_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None) -> int:
    """Run one command; -> exit code (2 for a user error, printed as ``error: ...``; 128 + the
    signal for a run stopped by SIGINT / SIGTERM, printed as ``interrupted: ...``)."""
    argv, debug = split_debug(sys.argv[1:] if argv is None else list(argv))
    try:
        return run_command(argv)
    except SystemExit as e:                                   # argparse: usage error or --help
        if isinstance(e.code, str):                           # a SystemExit("message")
            print(f"error: {e.code}", file=sys.stderr)
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except USER_ERRORS as e:
        if debug:
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"interrupted: {e}", file=sys.stderr)
        return 128 + e.signum
    except KeyboardInterrupt:                                 # Ctrl-C outside a stoppable loop
        if debug:
            raise
        print("interrupted", file=sys.stderr)
        return 130


def run_command(argv: list[str]) -> int:
    """Parse ``argv`` (command first) and run the command; errors propagate (for callers
    such as ``reproduce`` that chain commands; :func:`main` reports them)."""
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        _parser().parse_args(argv[:1] or ["--help"])
        return 2
    name = argv[0]
    module = importlib.import_module(COMMANDS[name][0])
    parser = argparse.ArgumentParser(prog=f"python -m sal_lite {name}", description=COMMANDS[name][1],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    module.add_arguments(parser)
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (or SAL_DEBUG=1)")
    args = parser.parse_args(argv[1:])
    return int(module.run(args) or 0)
