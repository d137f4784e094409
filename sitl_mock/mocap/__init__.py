"""sitl_mock as a motion-capture system: OptiTrack NatNet and Qualisys QTM RT streams of the true body pose.

:mod:`.model` (pure) decides what is captured and when it is sent; :mod:`.natnet_server` and :mod:`.qtm_server`
put it on the wire on 127.0.0.1.
"""

from sitl_mock.mocap.model import (MOCAP_EVENT_KINDS, PROTOCOL_FRAMES, PROTOCOLS, MocapConfig, MocapFrame, MocapModel,
                                   group_captures, stream_frame)

__all__ = ["MOCAP_EVENT_KINDS", "PROTOCOL_FRAMES", "PROTOCOLS", "MocapConfig", "MocapFrame", "MocapModel",
           "group_captures", "stream_frame", "make_server", "server_address"]


def make_server(protocol: str, config, port: int = 0):
    """A (not yet started) NatNetServer or QtmServer for ``protocol`` ('natnet' | 'qtm'); ``config``: a MocapConfig,
    or a sequence of them, one per rigid body it streams."""
    if protocol == "natnet":
        from sitl_mock.mocap.natnet_server import NatNetServer

        return NatNetServer(config, port)
    if protocol == "qtm":
        from sitl_mock.mocap.qtm_server import QtmServer

        return QtmServer(config, port)
    raise ValueError(f"mocap protocol {protocol!r}: choose one of {', '.join(PROTOCOLS)}")


def server_address(server) -> str:
    """"127.0.0.1:PORT" of a started mocap server ('' for None or one not started)."""
    return f"127.0.0.1:{server.port}" if server is not None and server.port else ""
