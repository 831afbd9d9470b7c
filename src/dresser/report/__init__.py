"""Self-contained HTML QA reports: a 3D view of source, target and result, the QA numbers, histograms.

``hair_page(binding, [(label, target_head, result), ...])`` and ``garment_page(binding, [(label, target_body,
result), ...])`` build a :class:`~dresser.report.page.Page`; ``write_page(path, page, inputs)`` writes it
atomically. Everything shown is computed from the geometry (per point or per face, :mod:`.measures`), so the
colours and the histograms are the same measures the QA report summarizes. ``files_page`` draws result files
together; :mod:`.render` takes pictures of a page with headless Chromium.
"""

from .files_page import files_page
from .garment_page import garment_page
from .hair_page import hair_page
from .page import Page, write_page

__all__ = ["hair_page", "garment_page", "files_page", "write_page", "Page"]
