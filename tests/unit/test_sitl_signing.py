"""Optional MAVLink 2 signing on the mock: unsigned frames are refused, signed ones answered."""

from nrd.link.codec import MavCodec
from sitl_mock.sim import SitlMock

KEY = bytes(range(32))


def _request(codec):
    return codec.pack("COMMAND_LONG", target_system=1, target_component=1, command=512, confirmation=0, param1=148,
                      param2=0, param3=0, param4=0, param5=0, param6=0, param7=0)


def _acks(frames, codec):
    return [m for _, b in frames for m in codec.feed(b) if m.get_type() == "COMMAND_ACK"]


def test_signed_mock_ignores_unsigned_and_answers_signed():
    mock = SitlMock("sih_quadx", signing_key=KEY)
    plain, signed = MavCodec(255, 190), MavCodec(255, 190, signing_key=KEY, signing_timestamp=1)
    mock.advance(1.0)
    mock.receive(_request(plain), 1.0)
    assert _acks(mock.advance(1.1), signed) == []
    assert mock.codec.counters.unsigned_rejected == 1
    mock.receive(_request(signed), 1.1)
    acks = _acks(mock.advance(1.2), signed)
    assert [a.result for a in acks] == [0]
