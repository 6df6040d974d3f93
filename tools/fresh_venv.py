"""snn-compile as a user installs it: the wheel, in empty virtual environments (``make fresh-venv``).

1. Builds the wheel from a copy of the working tree and checks what it carries: the packages and their
   data (the pinball YAMLs, the presets), no tests, caches, results or benchmarks.
2. Installs it with no extras into an empty venv: ``--summary`` and the reference target run; a target or
   a NIR import whose extra is missing exits 2 with one line naming ``pip install 'snn-compile[EXTRA]'``
   and no traceback.
3. Installs ``[torch,nir]`` into a second venv: the torch target runs, and a NIR export reads back.

Needs the package index (or the local wheels pip is configured with). Exits 0 when every check passes,
printing each; else 1 with the first failure. ``--keep DIR`` leaves the environments in DIR.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import venv
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: what the wheel must not carry, by path prefix
FORBIDDEN = ("tests/", "benchmarks/", "docs/", "tools/", ".cache/", "firmware/")


class Failed(Exception):
    pass


#: the environment of every command: nothing of the caller's Python set-up leaks into the fresh venvs
ENV = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV")}
TIMEOUT_S = 900


def sh(cmd, cwd=None, ok=(0,)):
    done = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, env=ENV,
                          timeout=TIMEOUT_S)
    if done.returncode not in ok:
        raise Failed(f"{' '.join(map(str, cmd))} exited {done.returncode}:\n{done.stdout[-2000:]}{done.stderr[-3000:]}")
    return done


def check(what: str, cond: bool, detail: str = "") -> None:
    if not cond:
        raise Failed(f"{what}: {detail}")
    print(f"  ok  {what}")


def build_wheel(work: Path) -> Path:
    """The wheel of the files git tracks or would track (the working tree, not caches or results)."""
    src = work / "src"
    files = sh(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT).stdout.splitlines()
    for rel in files:
        if (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, src / rel)
    sh([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation", "-w", work / "dist",
        src])
    (wheel,) = (work / "dist").glob("snn_compile-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    import tomllib

    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    sources = {str(Path(*pkg.split(".")) / f.name) for pkg in packages for f in (ROOT / Path(*pkg.split("."))).glob("*.py")}
    sources |= {str(f.relative_to(ROOT)) for f in (ROOT / "backends" / "lava" / "models").glob("*.py")}
    check("the wheel carries every module of its packages", sources <= set(names), str(sorted(sources - set(names))[:5]))
    check("the wheel carries the pinball YAMLs and presets",
          {"pinball_model/pinball.yaml", "pinball_model/pinball_lowlatency.yaml",
           "pinball_model/speed_calibration.json"} <= set(names))
    bad = [n for n in names if n.startswith(FORBIDDEN) or "/__pycache__/" in n]
    check("the wheel carries no tests, caches, results or benchmarks", not bad, str(bad[:5]))
    check("the wheel names its licence", any(n.endswith("licenses/LICENSE") for n in names))
    return wheel


def make_env(path: Path, wheel: Path, constraints: Path, extras: str = "") -> tuple[Path, str]:
    """A venv with the wheel, its dependencies held to the versions of the tested lock (the running
    environment's), so a new release upstream cannot change what this checks; returns the venv and the
    path of the pinball.yaml it installed."""
    venv.create(path, with_pip=True)
    py = path / "bin" / "python"
    # --no-compile: pip byte-compiles every module it installs (torch's thousands) unless told not to; the
    # bytecode is a cache Python writes on first import, and nothing here depends on it
    sh([py, "-m", "pip", "install", "--quiet", "--no-compile", "-c", constraints, f"{wheel}{extras}"])
    yaml = sh([py, "-c", "import pinball_model, pathlib; print(pathlib.Path(pinball_model.__file__).parent / "
                         "'pinball.yaml')"], cwd=path).stdout.strip()
    check(f"pinball.yaml comes from the installed wheel ({path.name})", yaml.startswith(str(path)), yaml)
    return path, yaml


def run_cli(env: Path, *args, cwd: Path, tool: str = "snn-compile"):
    return subprocess.run([str(env / "bin" / tool), *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env=ENV, timeout=TIMEOUT_S)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", metavar="DIR", help="build in DIR and leave it (default: a temporary folder)")
    args = ap.parse_args(argv)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="snn_fresh_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        print(f"building the wheel in {work}")
        wheel = build_wheel(work)
        constraints = work / "constraints.txt"
        frozen = sh([sys.executable, "-m", "pip", "freeze", "--exclude-editable"]).stdout.splitlines()
        constraints.write_text("\n".join(line for line in frozen if "==" in line) + "\n")
        print("an empty venv, no extras")
        env, yaml = make_env(work / "core", wheel, constraints)
        run = run_cli(env, "--version", cwd=work)
        check("snn-compile --version", run.returncode == 0 and run.stdout.startswith("snn-compile "), run.stdout)
        run = run_cli(env, yaml, "--summary", cwd=work)
        check("--summary of the installed pinball.yaml", run.returncode == 0 and "24,620" in run.stdout,
              run.stderr[-500:])
        run = run_cli(env, yaml, "--target", "reference", "--duration", "10", "--no-progress", cwd=work)
        check("the reference target runs", run.returncode == 0 and "ran 10 ms on reference" in run.stdout,
              run.stderr[-500:])
        for flags, extra in ((("--target", "brian2", "--duration", "5"), "brian2"),
                             (("--target", "torch", "--duration", "5"), "torch"),
                             (("--target", "spinnaker", "--map"), "spinnaker"),
                             (("--to-nir", work / "net.nir"), "nir")):
            run = run_cli(env, yaml, *flags, cwd=work)
            err = run.stderr.strip()
            check(f"{' '.join(map(str, flags[:2]))} without [{extra}]: exit 2, one line naming the extra",
                  run.returncode == 2 and f"pip install 'snn-compile[{extra}]'" in err and len(err.splitlines()) == 1,
                  f"exit {run.returncode}: {err[-800:]}")
        run = run_cli(env, "loop", "--backend", "reference", "--episodes", "1", "--max-sim-s", "2", "--quiet",
                      "--out", work / "loop", cwd=work, tool="snn-pinball")
        check("a closed-loop game and its report on the core install", run.returncode == 0 and
              (work / "loop" / "report.md").is_file(), run.stderr[-800:])
        print("a second venv with [torch,nir]")
        env, yaml = make_env(work / "torch_nir", wheel, constraints, "[torch,nir]")
        run = run_cli(env, yaml, "--target", "torch", "--duration", "10", "--no-progress", cwd=work)
        check("the torch target runs", run.returncode == 0 and "ran 10 ms on torch" in run.stdout, run.stderr[-500:])
        small = work / "small.yaml"
        small.write_text("dt: 1.0\npopulations:\n  input: {shape: [4, 4], model: SpikeSource}\n"
                         "  layer: {shape: [2, 2], model: LIF, params: {tau_m: 10.0, cm: 0.25}}\nprojections:\n"
                         "  - {pre: input, post: layer, receptor: excitatory, connector: {type: SumPool2d, size: 2},"
                         " weight: 0.5, delay: 1.0}\n")
        run = run_cli(env, small, "--to-nir", work / "small.nir", cwd=work)
        check("a NIR export (read back with nir.read)", run.returncode == 0 and (work / "small.nir").is_file(),
              run.stderr[-500:])
        run = run_cli(env, work / "small.nir", "--summary", cwd=work)
        check("a NIR import", run.returncode == 0 and "layer" in run.stdout, run.stderr[-500:])
    except Failed as e:
        print(f"FAILED: {e}")
        return 1
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    print("a fresh install works")
    return 0


if __name__ == "__main__":
    sys.exit(main())
