"""How a crowdtrack process joins the zenoh network: options, command-line flags, config.

Every service takes the same flags (:func:`add_zenoh_arguments`): ``--connect``
and ``--listen`` endpoints (repeatable), ``--mode`` and ``--zenoh-config`` (a
zenoh JSON5 file for what the flags do not cover: TLS, access control, ...).
Multicast scouting is off unless that file turns it on, so processes find each
other only through the endpoints given. With no endpoint and no file, a process
connects to the local router, ``tcp/127.0.0.1:7447`` (``crowdtrack router``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from crowdtrack.errors import InputError
from crowdtrack.net.flags import DEFAULT_ROUTER, add_zenoh_arguments

__all__ = ["DEFAULT_ROUTER", "ZenohOptions", "add_zenoh_arguments", "options_from_args"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_endpoint(e: str) -> str:
    proto, sep, addr = e.partition("/")
    if not sep or not proto or not addr or not proto.replace("-", "").isalnum():
        raise ValueError(f"{e!r} is not a zenoh endpoint (expected <protocol>/<address>, "
                         "e.g. tcp/127.0.0.1:7447)")
    return e


class ZenohOptions(_Model):
    """A zenoh session's mode and endpoints (TOML section ``[zenoh]``)."""

    mode: Literal["peer", "client", "router"] | None = Field(
        None, description="peer: talk to peers directly and through routers; client: only "
        "through one router; router: route for others (crowdtrack router); none: peer, or "
        "the config file's mode")
    connect: tuple[str, ...] = Field(
        (), max_length=64, description="endpoints to connect to, e.g. tcp/10.0.0.5:7447 "
        "(none, no listen and no config file: the local router " + DEFAULT_ROUTER + ")")
    listen: tuple[str, ...] = Field(
        (), max_length=64, description="endpoints to listen on, e.g. tcp/0.0.0.0:7447 "
        "(none: zenoh's default for the mode; peers take a random port)")
    config_file: Path | None = Field(
        None, description="a zenoh JSON5 configuration loaded first (TLS, access control, "
        "...); the other options override it; multicast scouting stays off unless it is "
        "switched on there")

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(_check_endpoint(e) for e in v)


def options_from_args(args: argparse.Namespace, base: ZenohOptions | None = None) -> ZenohOptions:
    """The options of :func:`add_zenoh_arguments`' flags over ``base`` (e.g. from a TOML file).

    A flag given replaces the base value (lists are replaced, not extended).
    """
    update: dict = {}
    if getattr(args, "connect", None):
        update["connect"] = tuple(args.connect)
    if getattr(args, "listen", None):
        update["listen"] = tuple(args.listen)
    if getattr(args, "mode", None):
        update["mode"] = args.mode
    if getattr(args, "zenoh_config", None):
        update["config_file"] = Path(args.zenoh_config)
    data = (base or ZenohOptions()).model_dump()
    data.update(update)
    try:
        return ZenohOptions.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        name = str(err["loc"][0]) if err["loc"] else "zenoh"
        where = {"config_file": "--zenoh-config"}.get(name, "--" + name)
        raise InputError(f"{where}: {err['msg'].removeprefix('Value error, ')}") from None
