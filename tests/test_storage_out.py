"""limbctl.io.storage: Storage files OpenSim's own TimeSeriesTable loads, written atomically."""

import numpy as np
import pytest

from limbctl.errors import LimbctlError
from limbctl.io import OutputSet
from limbctl.io.storage import storage_text, write_storage


def _series():
    t = np.arange(0.0, 0.5, 0.002)
    names = ["soleus_r", "tibant_r", "glmax1_r"]
    act = 0.5 + 0.4 * np.sin(np.outer(t, [3.0, 5.0, 7.0]))
    return t, names, act


def test_timeseriestable_loads_what_is_written(tmp_path):
    osim = pytest.importorskip("opensim")
    t, names, act = _series()
    with OutputSet(tmp_path) as out:
        write_storage(out, "activations.sto", "activations", t, names, act, comments=["Muscle activations [-]"])
        write_storage(out, "muscle_forces.sto", "muscle_forces", t, names, 1000 * act)
    table = osim.TimeSeriesTable(str(tmp_path / "activations.sto"))
    assert list(table.getColumnLabels()) == names
    assert table.getNumRows() == t.size
    got = np.array([[table.getDependentColumn(n)[i] for n in names] for i in range(t.size)])
    np.testing.assert_allclose(got, act, rtol=1e-8, atol=0)  # %.9g: nine significant digits
    np.testing.assert_allclose(np.array(table.getIndependentColumn()), t, atol=1e-12)
    assert table.getTableMetaDataAsString("inDegrees") == "no"
    forces = osim.Storage(str(tmp_path / "muscle_forces.sto"))  # the older class too
    assert forces.getSize() == t.size and forces.getColumnLabels().getSize() == 4


def test_reads_back_with_limbctls_reader(tmp_path):
    from limbctl.reference.opensim.storage import read_storage

    t, names, act = _series()
    p = tmp_path / "a.sto"
    p.write_text(storage_text("activations", t, names, act))
    st = read_storage(p)
    assert st.columns == tuple(names) and st.in_degrees is False
    np.testing.assert_allclose(st.data, act, rtol=1e-8)


def test_bad_series_refused_and_nothing_written(tmp_path):
    t, names, act = _series()
    act[3, 1] = np.nan
    with pytest.raises(LimbctlError, match=r"column 'tibant_r' at t=0.006 s is not finite"):
        with OutputSet(tmp_path / "out") as out:
            write_storage(out, "activations.sto", "activations", t, names, act)
    assert not (tmp_path / "out").exists()
    t, names, act = _series()
    with pytest.raises(LimbctlError, match="labels must be unique"):
        storage_text("x", t, ["a b", "c", "d"], act)
    with pytest.raises(LimbctlError, match="strictly increasing"):
        storage_text("x", t[::-1], names, act)
