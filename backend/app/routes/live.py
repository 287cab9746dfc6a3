"""WS /ws/live: samples and status frames (see backend/app/live.py)."""

import asyncio

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from backend.app.live import LiveClient

router = APIRouter(tags=["live"])

TRY_AGAIN_LATER = 1013


@router.websocket("/ws/live")
async def live(websocket: WebSocket) -> None:
    fanout = websocket.app.state.fanout
    await websocket.accept()
    client = fanout.subscribe()
    sender = asyncio.create_task(_send_frames(websocket, client))
    try:
        while True:
            receive = asyncio.create_task(websocket.receive())
            done, _ = await asyncio.wait({receive, sender}, return_when=asyncio.FIRST_COMPLETED)
            if sender in done:
                receive.cancel()
                break
            if receive.result()["type"] == "websocket.disconnect":
                break
    except WebSocketDisconnect:
        pass
    finally:
        fanout.unsubscribe(client)
        sender.cancel()


async def _send_frames(websocket: WebSocket, client: LiveClient) -> None:
    while (frame := await client.next_frame()) is not None:
        await websocket.send_text(frame)
    await websocket.close(code=TRY_AGAIN_LATER, reason="too far behind the live stream")
