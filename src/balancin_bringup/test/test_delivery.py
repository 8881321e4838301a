"""The delivery check: publishers' final counts against the bag and the graph's readers."""

from types import SimpleNamespace as NS

from balancin_bringup.report import delivery_check, final_counts


def _diag(name, **values):
    kv = [NS(key=k.replace('__', '.').replace('_S_', '/'), value=str(v)) for k, v in values.items()]
    return (0, NS(status=[NS(name=name, values=kv)]))


def _data(diags, recorded):
    data = {'/diagnostics': diags}
    data.update({t: [None] * n for t, n in recorded.items()})
    return data


def test_last_report_of_each_node_wins():
    d = [
        _diag('sim: simulator', **{'published__/x': 5}),
        _diag('sim: simulator', **{'published__/x': 9}),
    ]
    assert final_counts(d) == {'/x': 9}


def test_complete_bag_has_no_shortfall():
    d = [
        _diag(
            'balancin_imu: error model',
            **{'published__/imu/data_raw': 300, 'received__/balancin/ground_truth/imu': 300},
        ),
        _diag('balancin_sim: simulator', **{'published__/balancin/ground_truth/imu': 300}),
    ]
    out = delivery_check(None, _data(d, {'/imu/data_raw': 300, '/balancin/ground_truth/imu': 300}))
    assert out['shortfall'] == {}
    assert out['readers']['balancin_imu <- /balancin/ground_truth/imu']['lost'] == 0


def test_losses_of_the_recorder_and_of_a_reader_are_both_named():
    d = [
        _diag(
            'balancin_kf: tilt filter',
            **{'published__/imu/data': 280, 'received__/imu/data_raw': 280},
        ),
        _diag('balancin_imu: error model', **{'published__/imu/data_raw': 300}),
    ]
    out = delivery_check(None, _data(d, {'/imu/data': 275, '/imu/data_raw': 300}))
    assert out['shortfall']['/imu/data'] == {'sent': 280, 'recorded': 275, 'lost': 5}
    assert out['shortfall']['balancin_kf <- /imu/data_raw']['lost'] == 20


def test_a_readers_own_missing_count_is_named_beside_its_shortfall():
    d = [
        _diag(
            'balancin_kf: tilt filter',
            **{'published__/imu/data': 280, 'received__/imu/data_raw': 280, 'input_missing': 20},
        ),
        _diag('balancin_imu: error model', **{'published__/imu/data_raw': 300}),
    ]
    out = delivery_check(None, _data(d, {'/imu/data': 280, '/imu/data_raw': 300}))
    row = out['shortfall']['balancin_kf <- /imu/data_raw']
    assert (row['lost'], row['missing']) == (20, 20)
    assert out['readers']['balancin_kf <- /imu/data_raw']['missing'] == 20


def test_a_node_whose_final_report_missed_the_bag_is_named():
    d = [
        _diag(
            'balancin_sim: simulator', **{'published__/balancin/ground_truth': 300, 'final': 'true'}
        ),
        _diag('balancin_kf: tilt filter', **{'published__/imu/data': 250, 'received__/x': 250}),
        _diag('balancin_recorder: recorder', **{'recorded__/imu/data': 250}),
    ]
    out = delivery_check(None, _data(d, {'/balancin/ground_truth': 300, '/imu/data': 250}))
    assert out['not_final'] == ['balancin_kf']  # the recorder has no sent counts: not named
