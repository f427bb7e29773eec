"""``crane-gateway monitor``: a live view of what the gateway sees (docs/monitor.md).

Theory of operation
-------------------
- ``state.py``: the state model, pure like the decision core (no bus, no clock): decoded
  frames with their times in, an immutable, JSON-able ``Snapshot`` out.
- ``source.py``: the frames' way in, one decode path (``Codec.decode``) for a live bus
  read in batches on its own thread and for a log played in time; the ``Feed`` the views
  read (the model behind a lock, with the clock of its frames).
- ``tui.py`` and ``draw.py``: the terminal view (textual), redrawn at 10 Hz.
- ``web.py`` and ``static/``: the same view as a local web page (aiohttp), the snapshot
  streamed over a WebSocket at up to 20 Hz, a bounded queue per browser.

The monitor only receives: nothing in this package calls a bus's ``send``.
"""
