"""Evaluation: the full-shape protocol (:mod:`.evaluate`, ``python -m canon.evaluate``) and the
partial one (:mod:`.partial`, ``python -m canon.partial_eval``), their shared pieces, the metrics
(:mod:`.metrics`), and the report tools: results tables (:mod:`.tables`), training curves
(:mod:`.curves`), report comparison (:mod:`.compare`), per-pair matrices (:mod:`.pair_matrix`)."""
