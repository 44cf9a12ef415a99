"""Self-contained HTML reports: :mod:`.html` (the document model and renderer), :mod:`.draw`
(numpy overlays), :mod:`.collect` (one episode's report from a dataset)."""
