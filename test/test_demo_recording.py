"""The committed demo recording (docs/recordings/demo.mcap) is a finished MCAP file with
the recorder's default topics, and its page (demo.md) is what tools/record_demo.py writes
from the file itself (so the page cannot drift from the file)."""

from __future__ import annotations

import contextlib
import importlib.util
import io
from pathlib import Path

from rclpy.serialization import deserialize_message
from visualization_msgs.msg import MarkerArray

from uosc_ros.recording.mcap_read import read_messages
from uosc_ros.recording.topics import DEFAULT_TOPICS, selected

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / 'docs' / 'recordings' / 'demo.mcap'
# Published only on demand (a target sent, qp mode, the pose task): not in a recording of
# the demo.
NOT_PUBLISHED = {
    '/uosc_controller/disturbance_pose/*',
    '/uosc_controller/target',
    '/uosc_controller/target_pose',
    '/uosc_controller/qp/cost',
}


def test_the_demo_recording_is_complete_and_its_page_is_generated_from_it() -> None:
    """Finished file; every default topic that the demo publishes is in it; a marker array
    decodes with rclpy; the committed page equals the tool's description of the file."""
    contents = read_messages(DEMO, decode=False)
    assert contents.complete
    topics = {m.topic for m in contents.messages}
    for entry in DEFAULT_TOPICS:
        if entry not in NOT_PUBLISHED:
            assert any(selected(t, [entry]) for t in topics), entry
    marker = contents.on('/uosc_controller/markers')[-1]
    array = deserialize_message(marker.data, MarkerArray)
    assert {m.ns for m in array.markers} >= {'links', 'joints', 'hand', 'path'}
    spec = importlib.util.spec_from_file_location('record_demo', ROOT / 'tools' / 'record_demo.py')
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert tool.main(['describe', str(DEMO)]) == 0
    assert out.getvalue() == (DEMO.with_suffix('.md')).read_text()
