"""The request body limit (`FLEXLAB_MAX_UPLOAD_MB`): a larger body gets 413 before any
route parses it."""

from __future__ import annotations

from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

MB = 1_000_000
SETTING = "FLEXLAB_MAX_UPLOAD_MB"


class BodyTooLarge(Exception):
    """Raised into the route reading a body once more than the limit has arrived."""


class BodyLimit:
    """ASGI middleware: an HTTP request whose body is larger than `max_bytes` gets 413,
    refused by its Content-Length before anything is read, or (a chunked body without one)
    as soon as more than the limit has arrived: the route's reading fails and whatever it
    answers is replaced by the 413."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = content_length(scope)
        if length is not None and length > self.max_bytes:
            await self.refusal(length)(scope, receive, send)
            return
        received = 0
        exceeded = started = False

        async def counted() -> Message:
            nonlocal received, exceeded
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    exceeded = True
                    raise BodyTooLarge
            return message

        async def answer(message: Message) -> None:
            nonlocal started
            if exceeded:  # the route's answer to a body cut short: replaced by the 413
                return
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted, answer)
        except Exception:
            if not exceeded:
                raise
        if exceeded and not started:
            await self.refusal(None)(scope, receive, send)

    def refusal(self, length: int | None) -> JSONResponse:
        """The 413: it names the limit and the setting (and the size sent, when known)."""
        sent = "more than that" if length is None else f"{length / MB:.1f} MB"
        return JSONResponse(
            status_code=413,
            content={
                "detail": f"the request body is larger than the limit of"
                f" {self.max_bytes / MB:g} MB ({SETTING}): {sent} sent"
            },
        )


def content_length(scope: Scope) -> int | None:
    """The request's Content-Length (None without one, or an unreadable one: the server
    refuses that itself)."""
    for name, value in scope["headers"]:
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None
