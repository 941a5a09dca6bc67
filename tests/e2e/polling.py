"""Waits on the app's state while the browser and the server catch up: ``wait_until`` (a Python-side
condition), ``open_viewer`` (the server has the tab and the tab shows the GUI), ``wait_for_text``
(a DOM condition polled every 50 ms); and ``image_rects``, where the GUI images lie on the page.

Each returns as soon as its condition holds, so the deadline is generous (minutes on a loaded machine)."""

from __future__ import annotations

import time


def wait_until(predicate, timeout_s: float = 10.0) -> bool:
    """True as soon as ``predicate()`` is; its last value after ``timeout_s`` seconds otherwise."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


DEADLINE_S = 300.0
"""Longest wait for anything in the browser (page load, GUI, scene nodes, text)."""
_BUTTON_SHOWN = "(names) => [...document.querySelectorAll('button')].some(b => names.includes(b.textContent.trim()))"


def open_viewer(page, app, *, buttons=("Play", "Pause"), deadline_s: float = DEADLINE_S) -> None:
    """Load ``app`` in ``page``; return once the server has the tab as a client and the tab shows the
    GUI (a button named one of ``buttons``)."""
    page.set_default_timeout(deadline_s * 1000)  # clicks and fills on a busy page too
    before = set(app.server.get_clients())
    page.goto(app.url, timeout=deadline_s * 1000)
    assert wait_until(lambda: set(app.server.get_clients()) - before, deadline_s), "the tab never connected"
    page.wait_for_function(_BUTTON_SHOWN, arg=list(buttons), polling=50, timeout=deadline_s * 1000)


def wait_for_text(page, text: str, *, deadline_s: float = DEADLINE_S) -> None:
    """Wait until ``text`` is in the page (GUI updates arrive over the websocket, late on a loaded machine)."""
    page.wait_for_function("(text) => document.body.textContent.includes(text)", arg=text, polling=50,
                           timeout=deadline_s * 1000)


def image_rects(page) -> dict[str, dict]:
    """The GUI images' boxes on the page by their label: ``{label: {left, top, right, bottom, loaded}}``."""
    return page.evaluate("""() => Object.fromEntries([...document.querySelectorAll('img')].map(img => {
        const label = img.parentElement?.previousElementSibling?.textContent ?? '';
        const r = img.getBoundingClientRect();
        return [label, {left: r.left, top: r.top, right: r.right, bottom: r.bottom,
                        loaded: img.complete && img.naturalWidth > 8}];
    }))""")
