"""Studies: one script per study, each with ``main(argv)``; run with ``pendjax study run NAME``.

This folder installs as ``pendjax.studies``.
"""

import importlib

#: Study name -> (module, one-line description).
STUDIES = {
    "pole_sweep_000": ("pendjax.studies.pole_sweep_000",
                       "000: the document's pole sweep from 5° and 30°, batched, under the 0.45 N hard limit"),
    "robustness": ("pendjax.studies.robustness",
                   "000 push margins, a 004-style robustness table and a basin map, by vectorised bisection"),
}


def load(name: str):
    """Import a study module by name; unknown names raise ``ValueError`` listing the known ones."""
    try:
        module, _ = STUDIES[name]
    except KeyError:
        raise ValueError(f"unknown study {name!r}; known: {sorted(STUDIES)}") from None
    return importlib.import_module(module)
