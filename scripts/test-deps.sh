#!/usr/bin/env bash
# The Debian packages the tests need, installed where missing: `make test-deps`, which `make test` runs first.
#
#   libegl1 libopengl0 libgl1 libgl1-mesa-dri   MuJoCo's headless rendering through EGL (MUJOCO_GL=egl, the
#                                               default): PyOpenGL loads GL entry points from libopengl0, and
#                                               libgl1-mesa-dri is the llvmpipe software driver
#   libosmesa6                                  the OSMesa fallback (MUJOCO_GL=osmesa)
#   chromium chromium-driver                    tests/test_browser.py opens a notebook in JupyterLab with Selenium
#
# The Slurm tests install and start their own cluster (scripts/slurm-local.sh). Package names given as
# arguments are installed with these (.ci/run adds its own). As root: one `apt-get install` of what is
# missing, nothing when all is there. Otherwise it names what is missing and the command that installs it;
# without the libraries of the GL backend in use MuJoCo does not import, so that stops here, while without
# Chromium the suite runs and skips the browser test, naming what it lacks.
set -euo pipefail

GL=(libegl1 libopengl0 libgl1 libgl1-mesa-dri libosmesa6)
BROWSER=(chromium chromium-driver)
packages=("${GL[@]}" "${BROWSER[@]}" "$@")

log() { echo "test-deps: $*" >&2; }
installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }

if ! command -v dpkg-query >/dev/null; then
    log "not a Debian system: install the equivalents of ${packages[*]} (the tests' GL and browser) yourself"
    exit 0
fi
missing=()
for package in "${packages[@]}"; do
    installed "$package" || missing+=("$package")
done
if ((${#missing[@]} == 0)); then
    log "all installed (${packages[*]})"
    exit 0
fi
if [ "$(id -u)" = 0 ]; then
    log "installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    # dpkg's progress only bloats the log; apt's errors go to stderr.
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    log "installed ${missing[*]}"
    exit 0
fi
log "missing ${missing[*]}: install with \`sudo make test-deps\` (or \`sudo apt-get install ${missing[*]}\`)"
# The libraries of the backend the tests render with (MUJOCO_GL, egl unless set): MuJoCo does not import without them.
if [ "${MUJOCO_GL:-egl}" = osmesa ]; then needed=(libosmesa6); else needed=(libegl1 libopengl0 libgl1 libgl1-mesa-dri); fi
for package in "${missing[@]}"; do
    case " ${needed[*]} " in
        *" $package "*) log "stopping: MUJOCO_GL=${MUJOCO_GL:-egl} cannot render without $package"; exit 1 ;;
    esac
done
log "going on without them: the tests that need them are skipped, each naming what it lacks and how to install it"
