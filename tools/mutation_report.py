"""Kill rate per module of the last `make mutants` run (mutmut 3), and every mutant that was not killed.

Reads `mutmut results --all true` (one line per mutant: ``module.function__mutmut_N: status``) and writes
a Markdown report: per module the mutants that were killed (a test failed), timed out (counted as killed:
an endless loop, under a time limit well above the tests' own time), survived, had no covering test, or
were not run; then, per surviving mutant, its diff (``mutmut show``), so each can be killed or explained.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

KILLED = {"killed", "timeout"}


def _tokens(line: str) -> list[tuple[int, str]] | None:
    import io
    import tokenize

    try:
        return [(t.type, t.string) for t in tokenize.generate_tokens(io.StringIO(line.strip() + "\n").readline)
                if t.type not in (tokenize.NEWLINE, tokenize.NL, tokenize.ENDMARKER, tokenize.COMMENT)]
    except (tokenize.TokenError, IndentationError, SyntaxError):
        return None


def message_only(diff: str) -> bool:
    """A mutant that changes nothing but the text of a message: every changed line differs from the
    original only inside string literals, and each changed literal is prose (it holds a space)."""
    import tokenize

    old = [x[1:] for x in diff.splitlines() if x.startswith("-") and not x.startswith("---")]
    new = [x[1:] for x in diff.splitlines() if x.startswith("+") and not x.startswith("+++")]
    if not old or len(old) != len(new):
        return False
    for a, b in zip(old, new):
        ta, tb = _tokens(a), _tokens(b)
        if ta is None or tb is None or len(ta) != len(tb):
            return False
        for (ka, sa), (kb, sb) in zip(ta, tb):
            if ka != kb:
                return False
            if ka == tokenize.STRING:
                if sa != sb and " " not in sa:
                    return False
            elif sa != sb:
                return False
    return True
ORDER = ["killed", "timeout", "survived", "no tests", "suspicious", "skipped", "not checked"]


def results(mutmut: str) -> list[tuple[str, str, str]]:
    """(module, mutant name, status) of every mutant."""
    out = subprocess.run([mutmut, "results", "--all", "true"], capture_output=True, text=True, check=True).stdout
    rows = []
    for line in out.splitlines():
        m = re.match(r"\s*(\S+): (.+)$", line)
        if not m:
            continue
        name, status = m.group(1), m.group(2).strip()
        module = re.split(r"\.x_|\.xǁ", name, maxsplit=1)[0]
        rows.append((module, name, status))
    return rows


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson interval of a proportion k / n (for a sampled kill rate)."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * ((p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5) / d
    return c - h, c + h


def pick(rows, per_module: int, seed: int, only: tuple[str, ...] = ()) -> list[str]:
    """A seeded random sample of up to ``per_module`` mutants of each module (all of a smaller one), of the
    modules whose dotted names start with one of ``only`` (every module when empty)."""
    import random

    rng = random.Random(seed)
    by: dict[str, list[str]] = defaultdict(list)
    for module, name, _ in rows:
        if not only or module.startswith(only):
            by[module].append(name)
    out = []
    for module in sorted(by):
        names = sorted(by[module])
        out += names if len(names) <= per_module else sorted(rng.sample(names, per_module))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pick", type=int, metavar="N",
                    help="print a seeded sample of N mutant names per module (for `mutmut run NAMES`) and exit")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="", metavar="PREFIXES",
                    help="with --pick: only the modules starting with one of these (comma-separated dotted names)")
    ap.add_argument("--mutmut", default=str(Path(sys.executable).with_name("mutmut")))
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/mutants.md"))
    ap.add_argument("--no-diffs", action="store_true", help="leave the survivors' diffs out")
    args = ap.parse_args(argv)
    rows = results(args.mutmut)
    if not rows:
        print("no mutants on record: run `make mutants` first", file=sys.stderr)
        return 2
    if args.pick:
        print(" ".join(pick(rows, args.pick, args.seed, tuple(p for p in args.only.split(",") if p))))
        return 0
    per: dict[str, Counter] = defaultdict(Counter)
    for module, _, status in rows:
        per[module][status] += 1
    lines = ["# Mutation testing (mutmut)", "",
             "`make mutants`; kill rate = (killed + timeout) / mutants run, with its 95 % Wilson interval where "
             "only a sample ran (`not checked`: not in the sample; `no tests`: no selected test reaches the code).",
             "",
             "| module | mutants | " + " | ".join(ORDER) + " | kill rate |",
             "|---|---|" + "---|" * len(ORDER) + "---|"]
    tot = Counter()
    for module in sorted(per):
        c = per[module]
        tot.update(c)
        run = sum(v for k, v in c.items() if k not in ("no tests", "not checked", "skipped"))
        k = sum(c[x] for x in KILLED)
        rate = f"{100.0 * k / run:.1f} %" if run else "–"
        if run and c.get("not checked"):
            lo, hi = wilson(k, run)
            rate += f" ({100 * lo:.0f}–{100 * hi:.0f} %, {run} sampled)"
        lines.append(f"| `{module}` | {sum(c.values())} | " + " | ".join(str(c.get(k, 0)) for k in ORDER)
                     + f" | {rate} |")
    run = sum(v for k, v in tot.items() if k not in ("no tests", "not checked", "skipped"))
    lines.append(f"| **all** | {sum(tot.values())} | " + " | ".join(str(tot.get(k, 0)) for k in ORDER)
                 + f" | {100.0 * sum(tot[k] for k in KILLED) / max(run, 1):.1f} % |")
    others = sorted(set(tot) - set(ORDER))
    if others:
        lines += ["", "Other statuses: " + ", ".join(f"{k} ({tot[k]})" for k in others)]
    survivors = [(m, n) for m, n, s in rows if s == "survived"]
    diffs = {n: subprocess.run([args.mutmut, "show", n], capture_output=True, text=True).stdout
             for _, n in survivors}
    prose = {n for n, d in diffs.items() if message_only(d)}
    if prose:
        lines += ["", f"{len(prose)} of the {len(survivors)} survivors change only the wording of a message "
                  "(an error's text or its fix); the tests match messages by their key phrase, so these are "
                  "listed but not chased. Kill rate without them, per module:", ""]
        for module in sorted(per):
            c = per[module]
            n_prose = sum(1 for m, n in survivors if m == module and n in prose)
            run = sum(v for k, v in c.items() if k not in ("no tests", "not checked", "skipped")) - n_prose
            if run:
                lines.append(f"- `{module}`: {100.0 * sum(c[k] for k in KILLED) / run:.1f} % "
                             f"({n_prose} message-only survivors)")
    lines += ["", f"## Surviving mutants ({len(survivors)})", ""]
    for module, name in survivors:
        tag = " (message text only)" if name in prose else ""
        if args.no_diffs:
            lines.append(f"- `{name}`{tag}")
            continue
        body = "\n".join(x for x in diffs[name].splitlines() if x.startswith(("+", "-", "@")) and not x.startswith(
            ("+++", "---")))
        lines += [f"### `{name}`{tag}", "", "```diff", body, "```", ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:len(per) + 8]))
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
