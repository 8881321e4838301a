"""The shipped Fast DDS profile: the settings docs/dds-and-executors.md explains (measured: docs/notes/delivery.md)."""

import xml.etree.ElementTree as ET

from balancin_common import dds

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def _root():
    return ET.parse(dds.profile_path()).getroot()


def test_discovery_between_participants_of_one_process_goes_through_the_transport():
    # FULL (the default) delivers discovery data in-process under a writer's lock;
    # a participant destroyed meanwhile deadlocked (Fast DDS 2.14.5, docs Loose ends)
    found = _root().findall('f:library_settings/f:intraprocess_delivery', NS)
    assert [e.text.strip() for e in found] == ['USER_DATA_ONLY']


def test_only_the_loopback_udp_transport_with_big_buffers():
    root = _root()
    part = root.find('f:profiles/f:participant', NS)
    assert part.find('f:rtps/f:useBuiltinTransports', NS).text.strip() == 'false'
    ids = [e.text.strip() for e in part.findall('f:rtps/f:userTransports/f:transport_id', NS)]
    descs = {
        d.find('f:transport_id', NS).text.strip(): d
        for d in root.findall('f:profiles/f:transport_descriptors/f:transport_descriptor', NS)
    }
    assert len(ids) == 1 and descs[ids[0]].find('f:type', NS).text.strip() == 'UDPv4'
    white = descs[ids[0]].findall('f:interfaceWhiteList/f:address', NS)
    assert [a.text.strip() for a in white] == ['127.0.0.1']
    for tag in ('sendBufferSize', 'receiveBufferSize'):
        assert int(descs[ids[0]].find(f'f:{tag}', NS).text) == 4 * 1024 * 1024
