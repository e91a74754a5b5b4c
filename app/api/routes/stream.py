"""The state stream: ``WS /api/stream``, the state about 30 times a second from the one shared feed."""

from __future__ import annotations

from fastapi import APIRouter, WebSocket

from app.api.context import Context

router = APIRouter()


@router.websocket("/api/stream")
async def stream(websocket: WebSocket, context: Context):
    """State messages at STREAM_HZ, from the one shared feed; beyond its clients, closed with 1013.
    Without the token or from a foreign page it never gets here: refused at the handshake
    (app/api/security.py)."""
    feed = context.feed
    await websocket.accept()
    if not feed.join():
        await websocket.close(code=1013, reason=f"{feed.max_clients} stream clients already; try again later")
        return
    try:
        sequence = 0
        while True:
            sequence, text = await feed.next(sequence)
            await websocket.send_text(text)
    except Exception:  # the client went away (or its connection broke): end its stream only
        return
    finally:
        feed.leave()
