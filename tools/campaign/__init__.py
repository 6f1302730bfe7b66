"""Monte Carlo campaigns for trade studies: a grid of filter and truth parameters times thousands of
runs, on Dask (an embedded local cluster by default, or an existing one).

- :mod:`.spec`: the spec file, its grid axes and cells (the data model);
- :mod:`.work`: one chunk's truth, filters and sums (a pure function of its task);
- :mod:`.chunks`: the tasks (the plan) and the chunks kept on disk (resume);
- :mod:`.stats`: each cell's totals from its chunks, and the account of the computing;
- :mod:`.engine`: the engines (embedded Dask, a cluster, this process) and the run;
- :mod:`.report`: results.csv / .parquet, summary.md and the plots.
"""

from .engine import Engine, run_campaign
from .spec import Cell, Spec
from .stats import CellStats, RunInfo

__all__ = ["Cell", "CellStats", "Engine", "RunInfo", "Spec", "run_campaign"]
