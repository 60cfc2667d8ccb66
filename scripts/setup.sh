#!/usr/bin/env bash
# Set up orthofric on Debian 12 (bookworm) or 13 (trixie), unattended.
#
#   1. system packages (dolfinx 0.9 and friends) from Debian; on Debian 12 from the trixie
#      suite, added with a low pin (priority 100) so nothing else is upgraded by it;
#   2. .venv from /usr/bin/python3 with --system-site-packages;
#   3. orthofric installed into it in editable mode with its test extras.
#
# Running it again is fast: each step is skipped when its result is already there.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"

say() { printf '[setup] %s\n' "$*"; }
fail() { printf '[setup] FAILED at step "%s"\n' "$1" >&2; exit 1; }

if [ "$(id -u)" -eq 0 ]; then SUDO=""; else SUDO="sudo"; fi

APT_PACKAGES=(
  python3-dolfinx-real python3-petsc4py-real python3-mpi4py python3-gmsh python3-pyvista
  python3-pytest python3-scipy python3-h5py python3-matplotlib python3-venv python3-pip
  python3-setuptools openmpi-bin libopenmpi-dev xvfb
  libopenblas0-pthread  # optimised BLAS: Debian's default reference BLAS makes dense F ~20x slower
)

system_ready() {
  /usr/bin/python3 - <<'PY' 2>/dev/null
import dolfinx, petsc4py, mpi4py, gmsh, pyvista, pytest, scipy, h5py, matplotlib  # noqa
major, minor = (int(x) for x in dolfinx.__version__.split(".")[:2])
assert (major, minor) >= (0, 9), dolfinx.__version__
PY
}

# ---- step 1: system packages ------------------------------------------------------------
packages_installed() {
  local n
  n=$(dpkg-query -W -f='${Status}\n' "${APT_PACKAGES[@]}" 2>/dev/null | grep -c "install ok installed")
  [ "$n" -eq "${#APT_PACKAGES[@]}" ]
}

if system_ready && command -v mpirun >/dev/null && packages_installed; then
  say "system packages: already installed (dolfinx $(/usr/bin/python3 -c 'import dolfinx; print(dolfinx.__version__)'))"
else
  version="$(cut -d. -f1 /etc/debian_version 2>/dev/null || echo unknown)"
  extra=()
  case "$version" in
    13|trixie*|forky*|sid*) say "Debian $version: installing from its own suite" ;;
    12|bookworm*)
      say "Debian 12: adding the trixie suite pinned at priority 100 (dolfinx 0.9 lives there)"
      $SUDO tee /etc/apt/sources.list.d/orthofric-trixie.sources >/dev/null <<'SRC' || fail "add trixie suite"
Types: deb
URIs: http://deb.debian.org/debian
Suites: trixie
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
      $SUDO tee /etc/apt/preferences.d/orthofric-trixie >/dev/null <<'PIN' || fail "pin trixie suite"
Package: *
Pin: release n=trixie
Pin-Priority: 100
PIN
      extra=(-t trixie)
      ;;
    *) fail "detect Debian version (found '$version'; expected 12 or 13)" ;;
  esac
  say "apt-get update"
  $SUDO apt-get update -q || fail "apt-get update"
  say "apt-get install ${extra[*]} ${APT_PACKAGES[*]} (a few minutes the first time)"
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
    "${extra[@]}" "${APT_PACKAGES[@]}" || fail "apt-get install"
  system_ready || fail "import dolfinx >= 0.9 with /usr/bin/python3 after install"
fi

# ---- step 2: virtual environment ---------------------------------------------------------
if [ -x .venv/bin/python ] && .venv/bin/python -c 'import dolfinx' 2>/dev/null; then
  say "virtual environment: .venv exists"
else
  say "creating .venv from /usr/bin/python3 --system-site-packages"
  rm -rf .venv
  /usr/bin/python3 -m venv --system-site-packages .venv || fail "create .venv"
fi

# ---- step 3: orthofric, editable, with test extras -------------------------------------
stamp=.venv/.orthofric-installed
if [ -f "$stamp" ] && [ "$stamp" -nt pyproject.toml ] && .venv/bin/python -c 'import orthofric, clarabel' 2>/dev/null && [ -x .venv/bin/ruff ]; then
  say "orthofric: already installed in .venv (editable)"
else
  say "pip install -e .[test] into .venv"
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-build-isolation -e '.[test]' \
    || fail "pip install -e .[test]"
  touch "$stamp"
fi
say "ready: $(.venv/bin/python -c 'import dolfinx, orthofric; print("dolfinx", dolfinx.__version__, "| orthofric", orthofric.__version__)')"
