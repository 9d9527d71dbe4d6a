"""Losses and soft maps: the three losses of the canonical embedding and their assembly per
pair (:mod:`.terms`), the soft correspondence applied without forming it (:mod:`.softmap`,
behind the numba kernels of :mod:`canon._kernels`). Imports nothing here, so that loading one
module does not load the others."""
