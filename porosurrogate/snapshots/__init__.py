"""Snapshot campaigns: designs over (kappa, width, speed), a resumable parallel runner
(local process pool or dask.distributed) and the netCDF dataset schema.

- ``design``: Sobol / Latin hypercube / grid / CSV designs and continuation chains;
- ``models``: the model callables a campaign runs (the bearing FOM, and a cheap
  confined-compression model with the same interface);
- ``campaign``: the runner (one task per chain, atomic per-sample records, resume);
- ``store``: run-folder records, the combined xarray/netCDF dataset, validation, VTU export.
"""

from .campaign import generate, run_campaign
from .design import Design, chains, from_csv, grid, lhs, make_design, sobol
from .models import BearingModel, ConfinedCompressionModel, make_model
from .store import SCHEMA, SCHEMA_VERSION, combine, export_vtu, open_dataset, summary

__all__ = [
    "Design", "chains", "from_csv", "grid", "lhs", "make_design", "sobol",
    "BearingModel", "ConfinedCompressionModel", "make_model",
    "generate", "run_campaign", "SCHEMA", "SCHEMA_VERSION", "combine", "export_vtu", "open_dataset", "summary",
]
