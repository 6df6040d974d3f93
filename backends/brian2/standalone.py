"""Worker: ``python -m backends.brian2.standalone JOB.npz OUT.npz`` builds and runs one
cpp_standalone project (see ``Brian2Program._standalone``)."""

import sys

import numpy as np


def main(job: str, out: str) -> None:
    from snn_graph import loads

    from .program import Brian2Program

    with np.load(job) as z:
        graph = loads(str(z["graph"]))
        batch, n_steps = int(z["batch"]), int(z["n_steps"])
        sources = {p.name: (z[f"{p.name}.idx"], z[f"{p.name}.times"]) for p in graph.sources()}
    prog = Brian2Program(graph, device="cpp_standalone", batch=batch)
    np.savez(out, **prog._standalone_build(sources, n_steps))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
