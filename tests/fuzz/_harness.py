"""Shared set-up of the atheris harnesses (``make fuzz``; not collected by pytest).

Each harness calls ``run(test_one_input, seeds)``: the seeds (real inputs: the sP network's YAML, event
files, NIR files, protocol messages) go into a fresh corpus folder under the system's temporary folder,
never into the checkout, and libFuzzer mutates them, guided by the coverage of our own modules
(``atheris.instrument_imports`` around their import). The harness accepts the project's errors
(``GraphError``, ``InputError``, ``NIRError``); any other exception is a finding, reported by libFuzzer
with the input that raised it (written to the corpus folder's parent, ``crash-*``).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT))


def run(test_one_input, seeds: dict[str, bytes]) -> None:
    import atheris

    work = Path(tempfile.mkdtemp(prefix=f"fuzz-{Path(sys.argv[0]).stem}-"))
    corpus = work / "corpus"
    corpus.mkdir()
    for name, data in seeds.items():
        (corpus / name).write_bytes(data)
    os.chdir(work)  # crash-* and leak-* files land here, beside the corpus
    args = [sys.argv[0], *sys.argv[1:], str(corpus)]
    print(f"{Path(sys.argv[0]).name}: corpus {corpus} ({len(seeds)} seeds); findings go to {work}", flush=True)
    atheris.Setup(args, test_one_input)
    atheris.Fuzz()
