#!/usr/bin/env bash
# The wheel as a user gets it (make wheel-check; CI runs it): built from the checkout with
# `python -m build`, checked with `twine check --strict`, its contents compared with the package's
# files, installed into a new virtual environment and run from outside the checkout:
# `swingup --version` must print the package's version, and `swingup run` must swing up the
# paper's case and write its design files and report.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

"$PY" -m build --outdir "$work/dist" . >"$work/build.log" 2>&1 || { cat "$work/build.log" >&2; echo "python -m build failed" >&2; exit 1; }
"$PY" -m twine check --strict "$work"/dist/*
wheel=$(ls "$work"/dist/swingup-*.whl)

# every module and data file of the package is in the wheel, and nothing of the tests
"$PY" - "$wheel" <<'EOF'
import subprocess, sys, zipfile
names = set(zipfile.ZipFile(sys.argv[1]).namelist())
tracked = subprocess.run(["git", "ls-files", "src/swingup"], capture_output=True, text=True, check=True).stdout.split()
expected = {p.removeprefix("src/") for p in tracked}
missing = sorted(expected - names)
if missing:
    sys.exit(f"the wheel lacks {len(missing)} package files: {missing[:10]}")
extra = sorted(n for n in names if n.startswith(("tests/", "benchmarks/", "docs/")))
if extra:
    sys.exit(f"the wheel carries files that are not the package's: {extra[:10]}")
print(f"{sys.argv[1].rsplit('/', 1)[-1]}: {len(expected)} package files, all in the wheel")
EOF

python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --quiet "$wheel"
version=$("$PY" -c 'import runpy; print(runpy.run_path("src/swingup/_version.py")["__version__"])')
cd "$work"  # away from the checkout: the installed package runs, not src/
got=$("$work/venv/bin/swingup" --version)
[ "$got" = "swingup $version" ] || { echo "swingup --version printed '$got', expected 'swingup $version'" >&2; exit 1; }
"$work/venv/bin/python" -c 'import importlib.resources as r, swingup; assert (r.files("swingup") / "py.typed").is_file(), "py.typed missing"'
SWINGUP_CACHE_DIR="$work/cache" "$work/venv/bin/swingup" run --out "$work/run" --no-animation >"$work/run.log" 2>&1 \
  || { cat "$work/run.log" >&2; echo "swingup run failed from the installed wheel" >&2; exit 1; }
for f in design.npz design.csv design.mat report.html summary.json fig9_open_vs_closed.png; do
  [ -s "$work/run/$f" ] || { echo "swingup run from the wheel did not write $f" >&2; exit 1; }
done
echo "the wheel installs into a new environment and runs: $got; swingup run wrote its design and report"
