"""API-key authentication: with ``api_keys`` set, every /v1 request names one and sees only its own jobs.

The key itself is never stored: a job's owner is a hash of the key.
"""
import hashlib
import hmac

from fastapi import Depends, Request
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from service.errors import ApiError

_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="An API key (when the service has keys).")
_bearer = HTTPBearer(auto_error=False, description="An API key as a bearer token (when the service has keys).")


def owner_of(key: str) -> str:
    """The owner id recorded on a job: a hash of the API key."""
    return hashlib.sha256(key.encode()).hexdigest()[:24]


async def caller(request: Request, header_key: str | None = Depends(_header),
                 bearer: HTTPAuthorizationCredentials | None = Depends(_bearer)) -> str | None:
    """Owner id of the request's API key; None when the service has no keys; 401 otherwise. ``async``: no
    I/O, so no threadpool hop (see service.deps)."""
    keys = request.app.state.settings.api_keys
    if not keys:
        return None
    given = header_key or (bearer.credentials if bearer else None)
    if not given or not any(hmac.compare_digest(given.encode(), k.encode()) for k in keys):
        raise ApiError(401, "a valid API key is required (X-API-Key header or Authorization: Bearer)",
                       headers={"WWW-Authenticate": "Bearer"})
    return owner_of(given)
