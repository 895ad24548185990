"""FastAPI dependencies: the deployment's objects, kept on app.state by create_app.

They are ``async def`` because they do no I/O: FastAPI runs a plain ``def`` dependency in its threadpool,
one thread hop per dependency per request, which under load (200 pollers) costs more than the request's
own work."""
from fastapi import Request

from jobstore.settings import Settings
from service.jobs import Jobs


async def jobs(request: Request) -> Jobs:
    return request.app.state.jobs


async def settings(request: Request) -> Settings:
    return request.app.state.settings
