"""cpreplicate.dataio.torchfile, the torch-free writer and reader of torch.save's format, against
torch itself: the bytes torch writes, what torch.load reads, and what the reader refuses."""

from __future__ import annotations

import io
import subprocess
import sys
import zipfile

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from cpreplicate.dataio import formats as F
from cpreplicate.dataio import torchfile as T
from cpreplicate.errors import BadInput

_DTYPES = sorted(T.STORAGES, key=str)
_arrays = st.sampled_from(_DTYPES).flatmap(
    lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)))
_keys = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)


def _as_torch(arr: np.ndarray) -> torch.Tensor:
    """The tensor torch would have built itself (torch.from_numpy keeps numpy's strides of
    an empty array, e.g. (0, 0), where torch's own contiguous tensors have (5, 1))."""
    return torch.from_numpy(arr).clone(memory_format=torch.contiguous_format)


def _torch_save(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _records(data: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return {name: z.read(name) for name in z.namelist()}


@given(st.dictionaries(_keys, _arrays, max_size=5))
def test_a_state_dict_is_torch_saves_record_for_record(sd):
    """data.pkl, the storages and the small records equal torch.save's bytes; only torch's
    .data/serialization_id (a hash of libstdc++'s std::hash) is left out."""
    ours = _records(T.dumps(sd))
    theirs = _records(_torch_save({k: _as_torch(v) for k, v in sd.items()}))
    assert theirs.pop("archive/.data/serialization_id")
    assert list(ours) == list(theirs)  # the same records, in the same order
    assert ours == theirs


@given(st.dictionaries(_keys, _arrays, max_size=5))
def test_torch_load_reads_it_back_bit_for_bit(sd):
    data = T.dumps(sd)
    F.check_torch_zip(data, "x")  # the readers' own check of a torch zip accepts it
    got = torch.load(io.BytesIO(data), weights_only=True)
    F.check_plain(got, "x")  # and every tensor is dense, exactly its storage's size
    assert list(got) == list(sd)
    for k, v in sd.items():
        assert got[k].dtype == _as_torch(v).dtype and tuple(got[k].shape) == v.shape
        assert got[k].numpy().tobytes() == np.ascontiguousarray(v).tobytes()  # bits, nan payloads and -0.0 too


_plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(1 << 130), 1 << 130) | st.floats(allow_nan=False) | st.text(max_size=8)
    | _arrays,
    lambda inner: st.lists(inner, max_size=4) | st.tuples(inner, inner)
    | st.dictionaries(st.text(max_size=6) | st.integers(0, 9), inner, max_size=4),
    max_leaves=20)


def _same(a, b, array_type) -> bool:
    """The same structure and types, arrays (as `array_type`) of the same dtype, shape and bits."""
    if isinstance(a, np.ndarray):
        got = b.numpy() if isinstance(b, torch.Tensor) else b
        return (isinstance(b, array_type) and got.dtype == a.dtype and got.shape == a.shape
                and got.tobytes() == a.tobytes())
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y, array_type) for x, y in zip(a, b))
    if isinstance(a, dict):
        return type(b) is dict and list(a) == list(b) and all(_same(a[k], b[k], array_type) for k in a)
    return type(a) is type(b) and a == b


@given(_plain)
def test_plain_data_round_trips_through_torch_load_and_loads(obj):
    """Checkpoints hold nested plain data (128-bit generator states among it): torch.load
    returns the same structure, arrays as tensors with their bits; `loads` as arrays."""
    data = T.dumps(obj)
    assert _same(obj, torch.load(io.BytesIO(data), weights_only=True), torch.Tensor)
    assert _same(obj, T.loads(data), np.ndarray)


@given(st.dictionaries(_keys, _arrays, max_size=5))
def test_loads_reads_what_torch_save_wrote_as_torch_load_does(sd):
    data = _torch_save({k: _as_torch(v) for k, v in sd.items()})
    assert _same(sd, T.loads(data), np.ndarray)
    got = T.loads(data)
    assert all(v.flags.writeable and v.flags.c_contiguous for v in got.values())  # arrays of their own


class _Plant:
    """A pickle that would run code when loaded."""

    def __reduce__(self):
        return (print, ("planted code ran",))


def _pickled(obj, protocol: int = 2) -> bytes:
    """`obj` as the data.pkl of an otherwise valid archive (one storage, data/0, of 4 floats)."""
    import pickle

    records = _records(T.dumps({"x": np.zeros(4, np.float32)}))
    records["archive/data.pkl"] = pickle.dumps(obj, protocol=protocol)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in records.items():
            z.writestr(name, data)
    return buf.getvalue()


def _with_record(data: bytes, name: str, value: bytes | None) -> bytes:
    records = _records(data)
    if value is None:
        del records[name]
    else:
        records[name] = value
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for n, d in records.items():
            z.writestr(n, d)
    return buf.getvalue()


_REFUSED = {
    # what torch.save writes but our files never hold
    "a view of a larger storage": lambda: _torch_save({"x": torch.zeros(64)[:4]}),
    "a view at an offset": lambda: _torch_save({"x": torch.zeros(8)[4:]}),
    "a transposed tensor": lambda: _torch_save({"x": torch.zeros(3, 4).t()}),
    "a meta tensor": lambda: _torch_save({"x": torch.empty(3, device="meta")}),
    "autograd state": lambda: _torch_save({"x": torch.zeros(3, requires_grad=True)}),
    "a Parameter": lambda: _torch_save({"x": torch.nn.Parameter(torch.zeros(3))}),
    "a torch dtype": lambda: _torch_save({"x": torch.float32}),
    "a complex tensor": lambda: _torch_save({"x": torch.zeros(2, dtype=torch.complex64)}),
    "a planted reduce": lambda: _torch_save({"x": _Plant()}),
    # what no writer of plain data writes
    "a planted pickle": lambda: _pickled(_Plant()),
    "protocol 4 (FRAME, STACK_GLOBAL)": lambda: _pickled({"x": 1}, protocol=4),
    "BUILD on an allowed object (sets its attributes)": lambda: _with_record(
        T.dumps({"x": 1}), "archive/data.pkl", b"\x80\x02ccollections\nOrderedDict\n)R}b."),
    "a storage record missing": lambda: _with_record(T.dumps({"x": np.zeros(4)}), "archive/data/0", None),
    "a storage record short": lambda: _with_record(T.dumps({"x": np.zeros(4)}), "archive/data/0", b"\0" * 8),
    "no data.pkl": lambda: _with_record(T.dumps({"x": 1}), "archive/data.pkl", None),
    "a byte order of neither kind": lambda: _with_record(T.dumps({"x": 1}), "archive/byteorder", b"middle"),
}


@pytest.mark.parametrize("case", sorted(_REFUSED))
def test_loads_refuses_anything_but_plain_data_and_exact_tensors(case, capsys):
    """torch.load(weights_only=True) admits some of these (views, meta tensors, dtypes),
    which check_tensor then refused; `loads` refuses them itself, and never runs code."""
    with pytest.raises(ValueError):
        T.loads(_REFUSED[case]())
    assert "planted code ran" not in capsys.readouterr().out


def test_a_big_endian_archive_reads_as_its_values():
    """torch.load reads byteorder "big" files (written on such machines); so does `loads`,
    into native arrays."""
    data = _with_record(T.dumps({"x": np.zeros(3)}), "archive/byteorder", b"big")
    data = _with_record(data, "archive/data/0", np.array([1.5, -2.0, 3.25], ">f8").tobytes())
    got = T.loads(data)["x"]
    assert got.dtype == np.float64 and got.dtype.isnative and got.tolist() == [1.5, -2.0, 3.25]


def test_the_bytes_do_not_depend_on_when_or_where_they_are_written():
    """A fixed date, no platform in the headers, little-endian data: a big-endian array
    writes the same bytes as its little-endian twin, and data is 64-byte aligned as torch's."""
    sd = {"w": np.arange(6, dtype=np.float64).reshape(2, 3)}
    data = T.dumps(sd)
    assert data == T.dumps({"w": sd["w"].astype(">f8")})
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        infos = z.infolist()
    assert {i.date_time for i in infos} == {(1980, 1, 1, 0, 0, 0)} and {i.create_system for i in infos} == {0}
    for i in infos:
        name_len, extra_len = int.from_bytes(data[i.header_offset + 26 : i.header_offset + 28], "little"), \
            int.from_bytes(data[i.header_offset + 28 : i.header_offset + 30], "little")
        assert (i.header_offset + 30 + name_len + extra_len) % T.ALIGNMENT == 0, i.filename


@pytest.mark.parametrize("bad", [np.float32(1.0), torch.zeros(2), object(), np.zeros(2, np.complex64), {1, 2}])
def test_anything_but_plain_data_and_arrays_is_refused(bad):
    """A numpy scalar or a tensor in a checkpoint would pickle as a global torch.load refuses
    (or write another format): the writer says so instead of writing it."""
    with pytest.raises(TypeError):
        T.dumps({"x": bad})


def test_the_writer_and_reader_never_import_torch():
    code = ("import sys, numpy as np; from cpreplicate.dataio import torchfile as T; "
            "T.loads(T.dumps({'w': np.zeros((2, 3), np.float32), 'n': [1, (2, 'x')]})); print('torch' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout == "False\n"


def test_a_non_finite_policy_is_still_never_written(tmp_path):
    """A run's outputs refuse it (outputs.encode_policy; a diverged learner keeps its last
    finite row), and load_policy refuses such a file written by anyone."""
    from cpreplicate.dataio.config import TrainParams
    from cpreplicate.engine import outputs, rows
    from cpreplicate.engine.batch import Finished
    from cpreplicate.engine.policy import load_policy

    row = rows.initial_row(0)
    row[3] = np.nan
    learner = Finished(0, 0, np.full(3, 20, dtype=np.int16), "diverged", 20.0, row)
    with pytest.raises(ValueError, match="non-finite"):
        outputs.write_outputs(1.0, [learner], TrainParams(), tmp_path)
    assert not (tmp_path / "seed-0" / "policy.pt").exists()
    sd = rows.state_dict_of(row)
    (tmp_path / "q.pt").write_bytes(T.dumps(sd))
    with pytest.raises(BadInput, match="non-finite"):
        load_policy(tmp_path / "q.pt")
