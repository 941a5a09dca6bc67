"""Write the bundled example: 12 images of detector results in the public results_*.pkl format.

Ground truth is random (classes, poses 0.5-1.5 m away, sizes); predictions are that ground truth
perturbed (a few degrees, ~2 cm, ~5% size), with some misses and false positives. It exercises
every part of ``nocs-studio eval``; it is not a model's output.

    .venv/bin/python examples/make_example_results.py examples/results
"""

from __future__ import annotations

import sys
from pathlib import Path

from benchmarks.synthetic_results import synthetic_results
from nocs_studio.io.results import write_result


def main(out_dir: str) -> None:
    for index, result in enumerate(synthetic_results(12, seed=2019)):
        write_result(Path(out_dir) / f"results_example_{index:04d}.pkl", result)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).parent / "results"))
