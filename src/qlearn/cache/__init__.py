"""What qlearn computes once and keeps: compiled programs and per-env values (imports no JAX).

- `cache_dir()`, `info()`, `clear()`, `enabled()`: the cache folder (`qlearn.cache.folder`).
- `compile_stats()`: this process's compiling and cache hits (`qlearn.cache.compilation`).
- `qlearn.cache.values`: per-env values (the optimum, the random policy's value) on disk.
"""

from qlearn.cache.compilation import compile_stats, configure
from qlearn.cache.folder import cache_dir, clear, enabled, info

__all__ = ["cache_dir", "clear", "compile_stats", "configure", "enabled", "info"]
