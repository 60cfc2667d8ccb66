#!/usr/bin/env bash
# Build the peer, dolfinx_contact (the asimov-contact repository of the Wells group, tag
# v0.9.0: Nitsche contact with Newton and GAMG for dolfinx 0.9), from source into a prefix of
# its own inside this checkout, against Debian's dolfinx 0.9 development packages.
# studies/benchmark_peer.py runs it side by side with orthofric.
#
#   PEER_SRC   where the source comes from (default: .peer/src if it is there, else the
#              mirror /work/.mirror/Wells-Group+asimov-contact/repo): a git directory (bare
#              or not), a git URL, or a source tree that holds cpp/ and python/
#   PEER_REF   the git tag or commit (default v0.9.0; ignored for a plain source tree)
#   PEER_PREFIX  where it goes (default .peer, git-ignored)
#   JOBS       parallel compile jobs (default 2)
#
# Layout: $PEER_PREFIX/src (the source), build-cpp, build-python, prefix (libdolfinx_contact,
# headers, CMake config), python (the dolfinx_contact package with its compiled cpp module).
# Use it with  PYTHONPATH=$PEER_PREFIX/python /usr/bin/python3 ...  (or source
# $PEER_PREFIX/env.sh). The Python module is built with CMake directly (no pip, no
# scikit-build-core), with /usr/bin/python3, the interpreter Debian's dolfinx belongs to.
#
# Running it again is fast: nothing is rebuilt when the stamp matches the source's commit.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"

say() { printf '[build_peer] %s\n' "$*"; }
fail() { printf '[build_peer] FAILED: %s\n' "$*" >&2; exit 1; }

PREFIX="$(mkdir -p "${PEER_PREFIX:-.peer}" && cd "${PEER_PREFIX:-.peer}" && pwd)"
REF="${PEER_REF:-v0.9.0}"
JOBS="${JOBS:-2}"
PY=/usr/bin/python3
MIRROR=/work/.mirror/Wells-Group+asimov-contact/repo
if [ -n "${PEER_SRC:-}" ]; then
  SRC="$PEER_SRC"
elif [ -d "$MIRROR" ]; then
  SRC="$MIRROR"
else
  SRC="$PREFIX/src"  # what an earlier run extracted, if any
fi

if [ "$(id -u)" -eq 0 ]; then SUDO=""; else SUDO="sudo"; fi

# ---- step 1: Debian's development packages ----------------------------------------------
# python3-dolfinx-real's development companions: libdolfinx-real-dev (headers, CMake config),
# libbasix-dev, nanobind for the bindings, and the toolchain.
APT_PACKAGES=(
  python3-dolfinx-real libdolfinx-dev libdolfinx-real-dev libbasix-dev python3-basix
  python3-petsc4py-real libpetsc-real3.22-dev nanobind-dev python3-nanobind python3-dev
  python3-cffi cmake ninja-build g++ git
)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -eq 0 ]; then
  say "Debian packages: already installed (${APT_PACKAGES[*]})"
else
  say "apt-get install ${missing[*]}"
  $SUDO apt-get update -q || fail "apt-get update"
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
    "${missing[@]}" || fail "apt-get install ${missing[*]}"
fi
dolfinx_version="$($PY -c 'import dolfinx; print(dolfinx.__version__)')" \
  || fail "import dolfinx with $PY"
case "$dolfinx_version" in
  0.9.*) say "dolfinx $dolfinx_version ($PY)" ;;
  *) fail "dolfinx $dolfinx_version found; the peer's $REF needs dolfinx 0.9" ;;
esac

# ---- step 2: the source --------------------------------------------------------------------
# a repository of its own (bare, or with .git), not a folder inside another one
is_git() { [ -e "$1/.git" ] || { [ -f "$1/HEAD" ] && [ -d "$1/objects" ]; }; }
commit=""
if [ -d "$SRC/cpp" ] && [ -d "$SRC/python" ] && ! is_git "$SRC"; then
  say "source: the tree $SRC (PEER_REF ignored)"
  tree="$(cd "$SRC" && pwd)"
  commit="$(cat "$tree/.commit" 2>/dev/null)" || commit="tree:$(cd "$SRC" && find cpp python -type f -printf '%P %s %T@\n' | sort | sha1sum | cut -c1-12)"
else
  gitdir=""
  if [ -d "$SRC" ] && is_git "$SRC"; then
    gitdir="$(cd "$SRC" && pwd)"; [ -e "$gitdir/.git" ] && gitdir="$gitdir/.git"
  elif [[ "$SRC" == *://* || "$SRC" == git@* ]]; then
    gitdir="$PREFIX/repo.git"
    if [ ! -d "$gitdir" ]; then
      say "git clone --bare $SRC"
      git clone -q --bare "$SRC" "$gitdir" || fail "git clone $SRC"
    fi
  else
    fail "no peer source at '$SRC'. Give one with PEER_SRC: a git URL of the asimov-contact
  repository (github.com/Wells-Group/asimov-contact), a clone of it, or an unpacked source tree
  of tag $REF (with cpp/ and python/), e.g.
    PEER_SRC=/path/to/asimov-contact bash scripts/build_peer.sh"
  fi
  commit="$(git --git-dir="$gitdir" rev-parse "$REF^{commit}" 2>/dev/null)" \
    || fail "$REF is not in $gitdir (set PEER_REF to a tag or commit it has)"
  tree="$PREFIX/src"
  if [ "$(cat "$tree/.commit" 2>/dev/null)" != "$commit" ]; then
    say "source: $REF ($commit) from $gitdir into $tree (cpp/ without its demos, python/)"
    rm -rf "$tree" && mkdir -p "$tree"
    # The demos hold large meshes that a partial mirror may lack; the library needs none.
    mapfile -t files < <(git --git-dir="$gitdir" ls-tree -r --name-only "$commit" -- cpp python \
      | grep -v -e '^cpp/demos/' -e '^python/demos/')
    git --git-dir="$gitdir" archive "$commit" -- "${files[@]}" 2>"$PREFIX/archive.log" \
      | tar -x -C "$tree" || fail "git archive $REF (log $PREFIX/archive.log)"
    echo "$commit" >"$tree/.commit"
  else
    say "source: $REF ($commit) already in $tree"
  fi
fi
[ -f "$tree/cpp/CMakeLists.txt" ] && [ -f "$tree/python/CMakeLists.txt" ] \
  || fail "$tree has no cpp/CMakeLists.txt and python/CMakeLists.txt"

# ---- step 3: build, unless the stamp says it is there --------------------------------------
stamp="$PREFIX/.built"
importable() {
  (cd / && PYTHONPATH="$PREFIX/python" OMP_NUM_THREADS=1 $PY -c \
    'import dolfinx_contact, dolfinx_contact.cpp; print(dolfinx_contact.__file__)' >/dev/null 2>&1)
}
if [ "$(cat "$stamp" 2>/dev/null)" = "$commit" ] && importable; then
  say "dolfinx_contact: already built from $commit in $PREFIX"
else
  rm -f "$stamp"
  say "C++ library: cmake + ninja -j$JOBS into $PREFIX/prefix (a few minutes on 2 cores)"
  cmake -G Ninja -S "$tree/cpp" -B "$PREFIX/build-cpp" -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_INSTALL_PREFIX="$PREFIX/prefix" -DPython3_EXECUTABLE=$PY -DPython_EXECUTABLE=$PY \
    >"$PREFIX/cmake-cpp.log" 2>&1 || { tail -30 "$PREFIX/cmake-cpp.log"; fail "cmake (cpp), log $PREFIX/cmake-cpp.log"; }
  ninja -C "$PREFIX/build-cpp" -j"$JOBS" install >"$PREFIX/ninja-cpp.log" 2>&1 \
    || { tail -30 "$PREFIX/ninja-cpp.log"; fail "ninja (cpp), log $PREFIX/ninja-cpp.log"; }
  cfg="$(dirname "$(find "$PREFIX/prefix" -name 'DOLFINX_CONTACTConfig.cmake' | head -1)")"
  [ -n "$cfg" ] || fail "no DOLFINX_CONTACTConfig.cmake under $PREFIX/prefix"
  say "Python module: cmake + ninja -j$JOBS (nanobind) against $cfg"
  cmake -G Ninja -S "$tree/python" -B "$PREFIX/build-python" -DCMAKE_BUILD_TYPE=Release \
    -DDOLFINX_CONTACT_DIR="$cfg" -DPython3_EXECUTABLE=$PY -DPython_EXECUTABLE=$PY \
    >"$PREFIX/cmake-python.log" 2>&1 || { tail -30 "$PREFIX/cmake-python.log"; fail "cmake (python), log $PREFIX/cmake-python.log"; }
  ninja -C "$PREFIX/build-python" -j"$JOBS" >"$PREFIX/ninja-python.log" 2>&1 \
    || { tail -30 "$PREFIX/ninja-python.log"; fail "ninja (python), log $PREFIX/ninja-python.log"; }
  rm -rf "$PREFIX/python" && mkdir -p "$PREFIX/python"
  cp -r "$tree/python/dolfinx_contact" "$PREFIX/python/"
  find "$PREFIX/build-python" -maxdepth 1 -name 'cpp*.so' -exec cp {} "$PREFIX/python/dolfinx_contact/" \;
  printf 'export PYTHONPATH=%s${PYTHONPATH:+:$PYTHONPATH}\n' "$PREFIX/python" >"$PREFIX/env.sh"
  importable || fail "import dolfinx_contact with PYTHONPATH=$PREFIX/python $PY"
  echo "$commit" >"$stamp"
  say "installed: $PREFIX/prefix/lib/libdolfinx_contact.so*, $PREFIX/prefix/include/dolfinx_contact,"
  say "           $PREFIX/python/dolfinx_contact (with $(cd "$PREFIX/python/dolfinx_contact" && ls cpp*.so))"
fi
say "ready: PYTHONPATH=$PREFIX/python $PY -c 'import dolfinx_contact'"
