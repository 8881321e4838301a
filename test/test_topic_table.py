"""The topic table of docs/interfaces.md is the one rendered from balancin_common.graph.TOPICS:
the topic contract is written once (regenerate it with
``./env.sh python -m balancin_common.graph --write docs/interfaces.md``)."""

from pathlib import Path

import pytest

from balancin_common import graph

INTERFACES = Path(__file__).resolve().parents[1] / 'docs' / 'interfaces.md'


def test_the_interfaces_table_is_rendered_from_the_graph_contract():
    text = INTERFACES.read_text(encoding='utf-8')
    assert text.count(graph.TABLE_BEGIN) == 1 and text.count(graph.TABLE_END) == 1
    assert graph.splice(text) == text, (
        'docs/interfaces.md differs from graph.TOPICS: run '
        '`./env.sh python -m balancin_common.graph --write docs/interfaces.md`'
    )


def test_every_graph_topic_has_a_row_with_its_type_and_publisher():
    rows = graph.topic_table().splitlines()[2:]
    assert len(rows) == len(graph.TOPICS) + 1  # + the filters beside the main one
    for t, row in zip(graph.TOPICS, rows):
        assert t.source and t.doc, t.name
        assert f'`/{t.name.lstrip("/")}`' in row and t.type.__name__ in row, row


def test_a_changed_contract_is_caught():
    """A stale table (a row edited by hand) is re-rendered, so the check above fails on it."""
    text = INTERFACES.read_text(encoding='utf-8')
    stale = text.replace(
        '| `/imu/data_raw` | sensor_msgs/Imu |', '| `/imu/raw` | sensor_msgs/Imu |'
    )
    assert stale != text and graph.splice(stale) == text


def test_splice_refuses_a_page_without_markers():
    with pytest.raises(ValueError, match='markers'):
        graph.splice('# no table here\n')
