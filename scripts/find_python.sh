#!/bin/sh
# Print the first Python interpreter that runs, of the candidates given:
#
#   sh scripts/find_python.sh python3.11 python3.13 python3
#
# Each candidate is a command or a path. A command that is on PATH but does not run
# (a pyenv shim for a version that is installed but not selected: "pyenv: python3.13:
# command not found") falls back to that version's interpreter under $(pyenv root),
# if one is installed. Prints nothing and exits 1 when no candidate runs.
for cand in "$@"; do
  if "$cand" -c 'import sys' >/dev/null 2>&1; then
    command -v "$cand" 2>/dev/null || echo "$cand"
    exit 0
  fi
  case $cand in
    python3.[0-9]*)
      root=$(pyenv root 2>/dev/null) || root=${PYENV_ROOT:-$HOME/.pyenv}
      ver=${cand#python}
      for exe in "$root"/versions/"$ver".*/bin/"$cand" "$root"/versions/"$ver"/bin/"$cand"; do
        if [ -x "$exe" ] && "$exe" -c 'import sys' >/dev/null 2>&1; then
          echo "$exe"
          exit 0
        fi
      done ;;
  esac
done
exit 1
