"""Reading uploads safely: size limits, content sniffing, decoded-pixel limits, JSON parsing.

Nothing here trusts a declared content type or file name: an image is whatever its first bytes
say it is, and a file name never reaches the file system.
"""

from __future__ import annotations

import json
from typing import Any

from fastapi import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from holoscene.detect.image import ImageInputError, probe_image
from service.errors import ApiError

#: The service's error code for each reason an image is refused (holoscene.detect.image).
IMAGE_ERROR_CODES = {"empty": "empty_upload", "unsupported": "unsupported_image",
                     "unreadable": "unreadable_image", "too_large": "image_too_large"}


class BodyTooLarge(StarletteHTTPException):
    """Raised while the body streams in, as soon as it passes the limit (answered as 413)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body is larger than the limit of {limit} bytes")


class BodySizeLimit:
    """ASGI middleware: refuse request bodies above ``limit`` bytes, declared or streamed."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length" and value.isdigit() and int(value) > self.limit:
                await _send_413(send, self.limit)
                return
        seen = 0

        async def counting_receive() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise BodyTooLarge(self.limit)
            return message

        await self.app(scope, counting_receive, send)


async def _send_413(send: Send, limit: int) -> None:
    body = json.dumps({"error": {"code": "too_large", "field": None, "message":
                       f"the request body is larger than the limit of {limit} bytes"}}).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


async def read_upload(upload: UploadFile, field: str, limit: int) -> bytes:
    """All bytes of one uploaded file: ApiError 413 naming ``field`` past ``limit`` bytes, 422
    ``empty_upload`` for a file of 0 bytes."""
    data = await upload.read(limit + 1)
    if len(data) > limit:
        raise ApiError(413, "too_large", f"larger than the limit of {limit} bytes", field)
    if not data:
        raise ApiError(422, "empty_upload", "is empty (0 bytes)", field)
    return data


def sniff_image(data: bytes, max_pixels: int, field: str = "image") -> tuple[str, int, int]:
    """Check ``data`` as the CLI does (:func:`holoscene.detect.image.probe_image`: JPEG, PNG,
    WebP, BMP, TIFF or GIF, at most ``max_pixels`` and 20,000 px a side); (format, w, h).

    Only the header is decoded, so a decompression bomb is refused before it is expanded.
    Raises ApiError 422 naming ``field``, its code from :data:`IMAGE_ERROR_CODES`.
    """
    try:
        return probe_image(data, max_pixels)
    except ImageInputError as exc:
        raise ApiError(422, IMAGE_ERROR_CODES[exc.reason], exc.message, field) from None


def parse_json_object(data: bytes | str, field: str) -> dict[str, Any]:
    """Decode UTF-8 JSON text that must hold an object; ApiError 422 naming ``field``."""
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
        value = json.loads(text)
    except UnicodeDecodeError:
        raise ApiError(422, "invalid_json", "not UTF-8 text", field) from None
    except json.JSONDecodeError as exc:
        raise ApiError(422, "invalid_json",
                       f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})",
                       field) from None
    except RecursionError:
        raise ApiError(422, "invalid_json", "JSON nested too deeply", field) from None
    if not isinstance(value, dict):
        raise ApiError(422, "invalid_json", f"expected a JSON object, got {type(value).__name__}",
                       field)
    return value
