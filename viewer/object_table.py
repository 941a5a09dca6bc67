"""The per-object table: class, score and errors of each shown detection, with a selection."""

from __future__ import annotations

import html
import math
from collections.abc import Callable

import viser

from nocs_studio.categories import CLASS_NAMES

from .object_rows import ObjectRow

NO_SELECTION = "(none)"
COLUMNS = ("#", "class", "score", "rot err (deg)", "trans err (cm)", "3D IoU", "size err (%)", "inliers (%)")


def _number(value: float, digits: int) -> str:
    return "-" if math.isnan(value) else f"{value:.{digits}f}"


def row_cells(row: ObjectRow) -> tuple[str, ...]:
    """The table cells of a row (``-`` where the detection has no matched GT or no known fit)."""
    return (str(row.index), CLASS_NAMES[row.class_id], f"{row.score:.2f}", _number(row.rotation_error_deg, 1),
            _number(row.translation_error_cm, 1), _number(row.iou_3d, 2), _number(row.size_error_pct, 1),
            _number(100 * row.inlier_ratio, 0))


def option_label(row: ObjectRow) -> str:
    """The selection dropdown's entry for a row, e.g. ``0: laptop 0.90``."""
    return f"{row.index}: {CLASS_NAMES[row.class_id]} {row.score:.2f}"


def table_html(rows: list[ObjectRow], *, selected: int | None) -> str:
    """An HTML table of ``rows``; the selected row is bold on a yellow background."""
    if not rows:
        return "<p>No detections shown.</p>"
    head = "".join(f"<th style='padding:0 4px'>{html.escape(c)}</th>" for c in COLUMNS)
    body = []
    for row in rows:
        style = " style='background:#fff3a0;font-weight:bold'" if row.index == selected else ""
        cells = "".join(f"<td style='padding:0 4px'>{html.escape(c)}</td>" for c in row_cells(row))
        body.append(f"<tr data-object='{row.index}'{style}>{cells}</tr>")
    return (f"<table class='object-table' style='font-size:0.8em;border-collapse:collapse'>"
            f"<tr>{head}</tr>{''.join(body)}</table>")


def detail_html(row: ObjectRow | None) -> str:
    """The selected object's details (empty without a selection)."""
    if row is None:
        return "<p class='object-detail'>Select an object to see its errors.</p>"
    if row.gt_index < 0:
        return (f"<p class='object-detail'><b>{html.escape(option_label(row))}</b>: "
                f"no ground truth of this class overlaps it.</p>")
    items = "".join(f"<li>{html.escape(c)}: {html.escape(v)}</li>" for c, v in zip(COLUMNS[3:], row_cells(row)[3:]))
    return (f"<div class='object-detail'><b>{html.escape(option_label(row))}</b> vs GT {row.gt_index}"
            f"<ul>{items}</ul></div>")


class ObjectTable:
    """Table and selection; ``on_select`` callbacks get the selected detection index or None."""

    def __init__(self, server: viser.ViserServer):
        gui = server.gui
        self._rows: list[ObjectRow] = []
        self._callbacks: list[Callable[[int | None], None]] = []
        self._updating = False
        with gui.add_folder("Objects"):
            self.select = gui.add_dropdown("Select object", (NO_SELECTION,), initial_value=NO_SELECTION)
            self.table = gui.add_html(table_html([], selected=None))
            self.detail = gui.add_html(detail_html(None))

        @self.select.on_update
        def _(_event) -> None:
            if not self._updating:
                selected = self.selected
                self._render(selected)
                for callback in self._callbacks:
                    callback(selected)

    def on_select(self, callback: Callable[[int | None], None]) -> Callable[[int | None], None]:
        """Decorator: ``callback(index or None)`` when the user selects an object."""
        self._callbacks.append(callback)
        return callback

    @property
    def selected(self) -> int | None:
        """The selected detection index, or None."""
        value = self.select.value
        if value == NO_SELECTION:
            return None
        index = int(value.split(":", 1)[0])
        return index if any(r.index == index for r in self._rows) else None

    def select_index(self, index: int | None) -> None:
        """Select detection ``index`` (None clears), as if the user had (fires ``on_select``)."""
        label = next((option_label(r) for r in self._rows if r.index == index), NO_SELECTION)
        self.select.value = label

    def set_rows(self, rows: list[ObjectRow]) -> int | None:
        """Show ``rows``; keep the selection when its detection is still listed. Returns it."""
        previous = self.selected
        self._rows = list(rows)
        options = (NO_SELECTION, *(option_label(r) for r in rows))
        keep = next((option_label(r) for r in rows if r.index == previous), NO_SELECTION)
        self._updating = True
        try:
            self.select.options = options
            self.select.value = keep
        finally:
            self._updating = False
        selected = self.selected
        self._render(selected)
        return selected

    def _render(self, selected: int | None) -> None:
        self.table.content = table_html(self._rows, selected=selected)
        self.detail.content = detail_html(next((r for r in self._rows if r.index == selected), None))
