"""Pictures of shapes and results: matplotlib figures of reports and curves (:mod:`.plots`),
the z-buffer rasteriser and PNG encoder of ``canon match``'s pictures (:mod:`.render`), and the
self-contained HTML 3D viewer (:mod:`.html_view`). NumPy (and matplotlib for the figures)."""
