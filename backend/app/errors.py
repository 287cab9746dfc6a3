"""Errors the routes raise and their JSON bodies: `detail` names the field."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel


class ErrorBody(BaseModel):
    """Every error: `detail` says what is wrong."""

    detail: str


class ValidationErrorBody(ErrorBody):
    """422: `field` is the dotted path of the first bad value; `errors` lists each bad value
    (`loc`, `msg`, `type`), as FastAPI's validation does."""

    field: str
    errors: list[dict[str, Any]]


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorBody, "description": "Missing or wrong operator token"},
    404: {"model": ErrorBody, "description": "No such run or preset"},
    409: {"model": ErrorBody, "description": "Run active, E-stop latched, lease held, name taken"},
    413: {"model": ErrorBody, "description": "The body is larger than FLEXLAB_MAX_UPLOAD_MB"},
    422: {"model": ValidationErrorBody, "description": "A bad value; `field` names it"},
    503: {"model": ErrorBody, "description": "The hardware worker is gone"},
}
"""The error bodies as the OpenAPI schema documents them (every route may answer these)."""


class Conflict(Exception):
    """409: the request is valid but the lab's state refuses it (run active, E-stop, lease).
    `extra`: further fields of the body beside `detail` (the pre-flight's
    `analysis`)."""

    def __init__(self, message: str, extra: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.extra = extra or {}


class GatewayTimeout(Exception):
    """504: the lab did not get there in time (homing)."""


class NotFound(Exception):
    """404."""


class Unavailable(Exception):
    """503: the hardware worker is gone."""


class InvalidInput(ValueError):
    """422 for a value FastAPI's validation cannot judge (e.g. a gain the controller lacks)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field

    def __reduce__(self) -> tuple:  # raised in the process pool too
        return type(self), (self.field, str(self))


QUOTE_CHARS = 200
"""The most characters of a 422's message (and of each part of its field's path): beyond,
cut with a marker, so no error body quotes more than this of the request's input."""
MAX_ERRORS = 20
"""The most entries of a 422's `errors` (a huge body may have a million bad values)."""


def excerpt(text: str, limit: int = QUOTE_CHARS) -> str:
    """`text` if it has at most `limit` characters; else its start, marked as cut."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… [cut at {limit} of {len(text)} characters]"


def _field_of(location: tuple | list) -> str:
    """('body', 'controller', 'kp') -> 'controller.kp'; ('query', 'limit') -> 'limit'."""
    parts = [str(part) for part in location[1:]] if len(location) > 1 else list(map(str, location))
    return ".".join(excerpt(part) for part in parts)


async def _validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = exc.errors()
    first = errors[0]
    if first["type"] == "json_invalid":  # loc is ('body', character offset)
        first = {**first, "msg": f"the body is not valid JSON ({first['ctx']['error']})"}
        field = "body"
    else:
        field = _field_of(first.get("loc", ()))
    message = excerpt(first["msg"])
    more = f" (and {len(errors) - MAX_ERRORS} more errors)" if len(errors) > MAX_ERRORS else ""
    return JSONResponse(
        status_code=422,
        content={
            "detail": (f"{field}: {message}" if field else message) + more,
            "field": field,
            "errors": jsonable_errors(errors[:MAX_ERRORS]),
        },
    )


def jsonable_errors(errors: list[dict]) -> list[dict]:
    """FastAPI's error list without the non-JSON `ctx` / `input` values, each message and
    path part at most QUOTE_CHARS long."""
    return [
        {
            "loc": [p if isinstance(p, int) else excerpt(str(p)) for p in e["loc"]],
            "msg": excerpt(e["msg"]),
            "type": e["type"],
        }
        for e in errors
    ]


async def _invalid_input(_request: Request, exc: InvalidInput) -> JSONResponse:
    field, message = excerpt(exc.field), excerpt(str(exc))
    error = {"loc": field.split("."), "msg": message, "type": "value_error"}
    return JSONResponse(
        status_code=422,
        content={"detail": f"{field}: {message}", "field": field, "errors": [error]},
    )


def _plain(status_code: int):
    async def handler(_request: Request, exc: Exception) -> JSONResponse:
        return JSONResponse(status_code=status_code, content={"detail": str(exc)})

    return handler


async def _conflict(_request: Request, exc: Conflict) -> JSONResponse:
    return JSONResponse(status_code=409, content={"detail": str(exc), **exc.extra})


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(InvalidInput, _invalid_input)
    app.add_exception_handler(Conflict, _conflict)
    app.add_exception_handler(GatewayTimeout, _plain(504))
    app.add_exception_handler(NotFound, _plain(404))
    app.add_exception_handler(Unavailable, _plain(503))
