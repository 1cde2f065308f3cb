"""Shared machinery of the algorithms (SB3's ``common``).

Every module with compiled kernels imports from here first, so this is where numba's cache is keyed by the
package's sources before any kernel is decorated (:mod:`sb3_ertsq.common.numba_cache`).
"""

from sb3_ertsq.common import numba_cache

numba_cache.install()
