#!/usr/bin/env bash
# The test run: set up (first time, including Debian's chromium for the dashboard's browser test
# and the GNSS consumers when running as root), then the static checks (ruff, mypy, import-linter: the first failure stops
# the run), then pytest.  Arguments go to pytest; with none, the whole suite (unit + integration +
# bench) runs, as CI does.  The quick tier (no processes, no bench):
#   bash scripts/test.sh -m "not integration and not bench"
# ARCHYTAS_SKIP_STATIC=1 skips the static checks (e.g. when re-running one test).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh"
if [ "$(id -u)" = 0 ] && ! command -v chromium >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
     chromium chromium-driver >/dev/null) || echo "warning: could not install chromium; the browser test will skip" >&2
fi
# the GNSS consumers the bridge is proven with (RTKLIB's str2str, gpsd, gpspipe, curl) and the
# EGM96 grid behind NAV-PVT hMSL (proj-data's egm96_15.gtx); missing ones make their tests skip
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && { ! command -v str2str >/dev/null 2>&1 \
     || ! command -v gpspipe >/dev/null 2>&1 || ! command -v curl >/dev/null 2>&1 \
     || [ ! -f /usr/share/proj/egm96_15.gtx ]; }; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
     rtklib gpsd gpsd-clients curl proj-data >/dev/null) \
    || echo "warning: could not install rtklib/gpsd/proj-data; their tests will skip" >&2
fi
cd "$ROOT"

static_check() {
  local what="$1"
  shift
  echo "== $what: $*" >&2
  if ! "$@"; then
    echo "FAILED: $what ($*); fix it before the tests run (see docs/architecture.md, 'Checks')" >&2
    exit 1
  fi
}

if [ "${ARCHYTAS_SKIP_STATIC:-0}" != 1 ]; then
  static_check "lint" ruff check .
  static_check "types" mypy
  static_check "layers" lint-imports
fi
exec python -m pytest "$@"
