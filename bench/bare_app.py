"""The baseline of the server benchmark: a bare FastAPI app with one small JSON route, served
by the same uvicorn, so that the Avatar's REST latency can be read against the framework's."""

from __future__ import annotations

from fastapi import FastAPI

app = FastAPI()


@app.get("/v1/health")
async def health() -> dict[str, str]:
    return {"status": "ok"}
