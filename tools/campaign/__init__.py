"""Monte Carlo campaigns for trade studies: a grid of filter and truth parameters times thousands of
runs, on Dask (an embedded local cluster by default, or an existing one).

- :mod:`.spec`: the spec file, its grid axes and cells (the data model);
- :mod:`.work`: one chunk's truth, filters and sums (a pure function of its task);
- :mod:`.engine`: tasks, the chunks kept on disk (resume), the engines, the totals;
- :mod:`.report`: results.csv / .parquet, summary.md and the plots.
"""

from .engine import CellStats, Engine, RunInfo, run_campaign
from .spec import Cell, Spec

__all__ = ["Cell", "CellStats", "Engine", "RunInfo", "Spec", "run_campaign"]
