"""FastAPI dependencies: the deployment's objects, kept on app.state by create_app."""
from fastapi import Request

from jobstore.settings import Settings
from service.jobs import Jobs


def jobs(request: Request) -> Jobs:
    return request.app.state.jobs


def settings(request: Request) -> Settings:
    return request.app.state.settings
