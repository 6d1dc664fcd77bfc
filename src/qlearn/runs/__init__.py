"""The run folder: what a training run leaves on disk, how it is written safely and read back.

One module per idea:

    contents.py         what a run folder holds: save_result, load (LoadedRun), read_summary, list_runs
    folder.py           one writer per folder (an OS lock), overwrite by swap, sibling names
    listing.py          read_record, the listing that names a broken folder and lists the rest
    storage.py          atomic writes, storage errors (no space, no permission) as StorageError
    files.py            write_json, write_npy, write_npz (atomic)
    safe_files.py       readers of untrusted files (JSON, .npy, .npz, .msgpack, CSV): one sentence each
    checkpoint_file.py  the checked checkpoint.npz

Names are loaded on first use (PEP 562), so `qlearn.runs.read_record` and `list_runs` import no JAX.
"""

from __future__ import annotations

from qlearn._lazy import homes_of, lazy_names

# module -> the names it defines that `qlearn.runs.NAME` offers (whole module names: the import-graph
# test reads them).
_MODULES = {
    "qlearn.runs.contents": ("RUN_FORMAT", "DEFAULT_ROOT", "METRICS_KEYS", "default_run_dir", "versions",
                             "run_record", "save_checkpoint", "save_result", "LoadedRun", "load",
                             "read_summary", "load_checkpoint", "evaluate_run", "list_runs", "Checkpointer",
                             "read_record", "write_json", "write_npy", "write_npz", "atomic_write"),
}
__getattr__, __dir__ = lazy_names(__name__, homes_of(_MODULES))
