"""Tune both schemes from the paper's presets; the same as ``dajax tune``.

    python tune/tune_gains.py --steps 40 --out runs/tune
    python tune/tune_gains.py --resume runs/tune      # continue an interrupted run

Runs in float64 and prints the before-and-after table; the run folder holds the
configuration, the tuned gains (JSON, loadable with dajax.Gains.from_dict), the history
(CSV) and the figures.
"""

import sys

from dajax.cli import main

if __name__ == "__main__":
    sys.exit(main(["tune", *sys.argv[1:]]))
