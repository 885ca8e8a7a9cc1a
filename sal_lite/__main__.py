import os
import signal
import sys

from .cli import main

code = main()
if code == 128 + signal.SIGINT:
    # Ctrl-C has been reported ("interrupted ..."). If it landed while a C extension ran
    # Python code during an import, CPython keeps a flag that makes the process end by
    # SIGINT (-2) after finalisation whatever the exit code; exit with 130 directly instead
    # (every lock and temp file is released by the context managers that main unwound).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
raise SystemExit(code)
