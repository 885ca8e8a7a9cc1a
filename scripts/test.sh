#!/usr/bin/env bash
# The whole test suite: unit tests + every notebook executed under nbval (cells marked
# NBVAL_CHECK_OUTPUT must reproduce their stored output). Sets up .venv first if missing.
# Extra arguments go to pytest.
#
# SAL_TEST_FOUNDATION=1 (set by CI) also installs the optional foundation extra
# (.venv-foundation: torch 2.14.1 + torchvision 0.29.1 + segment-anything + open-clip-torch,
# ~7 GB) and runs the real SAM / OpenCLIP adapters with random weights.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MPLBACKEND=Agg
status=0
.venv/bin/python -m pytest tests notebooks --nbval-lax --nbval-current-env -p no:cacheprovider "$@" || status=$?
if [ "${SAL_TEST_FOUNDATION:-0}" = "1" ]; then
  [ -x .venv-foundation/bin/python ] && .venv-foundation/bin/python -c "import segment_anything, open_clip" 2>/dev/null \
    || bash scripts/setup_foundation.sh
  .venv-foundation/bin/python -m pytest tests/test_sam_backend.py tests/test_openclip_backend.py tests/test_amg_reference.py \
    -p no:cacheprovider -rs || status=$?
fi
exit $status
