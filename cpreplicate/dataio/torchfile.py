"""torch.save's file format without torch: policy.pt and checkpoint payloads.

Importing torch costs about two seconds, more than the compiled backend needs to train a
small run, and forked workers inherit whatever the driver loaded; so training writes and
reads its torch files itself. `dumps(obj)` is the zip archive torch.save(obj) writes,
record for record (archive/data.pkl, .format_version, .storage_alignment, byteorder,
data/N, version), for plain data: dicts, lists, tuples, strings, integers, floats,
booleans, None, and numpy arrays, which become tensors of their dtype and shape.
`torch.load(..., weights_only=True)` reads it back bit for bit.

data.pkl is what torch's pickler writes for the same object (tests/dataio/test_torchfile.py pins
the bytes): pickle protocol 2 by pickle's pure-Python pickler, each array reduced to
``torch._utils._rebuild_tensor_v2(storage, 0, shape, stride, False, OrderedDict())`` with
its storage a persistent id ``("storage", torch.<Type>Storage, key, "cpu", numel)``. The
two torch names are written as GLOBAL opcodes (`_Name`), never imported. The archive is
deterministic and machine-independent: every entry stored, dated 1980-01-01, its data
64-byte aligned as torch aligns it, little-endian data; torch's
`.data/serialization_id` (a hash of libstdc++'s std::hash) is left out, as torch.load
allows.

`loads(data)` reads such a file back, whoever wrote it, as torch.load(weights_only=True)
does and narrower still: pickle's pure-Python unpickler with only the opcodes protocol 2
uses for plain data (none that builds or calls an object but REDUCE), and only three
globals, whatever the file names: the tensor rebuild (a dense CPU tensor exactly the size
of its storage, no autograd state: an array), the storage types of `STORAGES`, and an
empty OrderedDict (a tensor's hooks). Anything else is a ValueError before any object of
it exists; no code the file names ever runs.
"""

from __future__ import annotations

import collections
import io
import math
import pickle
import struct
import zipfile

import numpy as np

ARCHIVE = "archive"  # the record prefix torch.save gives a file object's archive
ALIGNMENT = 64  # torch's .storage_alignment: each record's data starts at a multiple of it
_DATE = (1980, 1, 1, 0, 0, 0)  # a fixed date: the bytes never depend on when they were written
_PAD_ID = 0x4246  # "FB": the extra-field id torch's writer pads local headers with

# numpy dtype -> the torch storage class of its tensors
STORAGES = {
    np.dtype(np.float16): "HalfStorage",
    np.dtype(np.float32): "FloatStorage",
    np.dtype(np.float64): "DoubleStorage",
    np.dtype(np.int8): "CharStorage",
    np.dtype(np.uint8): "ByteStorage",
    np.dtype(np.int16): "ShortStorage",
    np.dtype(np.int32): "IntStorage",
    np.dtype(np.int64): "LongStorage",
    np.dtype(np.bool_): "BoolStorage",
}


class _Name:
    """A global of torch's the pickle names (written as a GLOBAL opcode, never looked up)."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name

    def __call__(self, *args):  # pickle's save_reduce requires a callable
        raise TypeError(f"{self.module}.{self.name} stands for torch's and cannot be called")


_REBUILD = _Name("torch._utils", "_rebuild_tensor_v2")
_STORAGE_NAMES = {dt: _Name("torch", name) for dt, name in STORAGES.items()}
_PLAIN = (dict, list, tuple, str, int, float, bool, type(None), collections.OrderedDict, _Name)


class _Storage:
    """One array's data, as a torch storage: pickled as its persistent id."""

    def __init__(self, pid: tuple, data: bytes):
        self.pid, self.data = pid, data


class _Pickler(pickle._Pickler):  # the pure-Python pickler: its dispatch table is a dict we may extend
    dispatch = dict(pickle._Pickler.dispatch)

    def __init__(self, file):
        super().__init__(file, protocol=2)  # torch.save's DEFAULT_PROTOCOL
        self.storages: list[_Storage] = []

    def _save_name(self, obj: _Name) -> None:
        self.write(pickle.GLOBAL + f"{obj.module}\n{obj.name}\n".encode("ascii"))  # type: ignore[attr-defined]  # pickle._Pickler has it; typeshed stubs only Pickler
        self.memoize(obj)  # type: ignore[attr-defined]  # as above

    dispatch[_Name] = _save_name  # type: ignore[assignment]  # the pure-Python dispatch table maps a type to its save method

    def persistent_id(self, obj):
        return obj.pid if type(obj) is _Storage else None

    def reducer_override(self, obj):
        if type(obj) is np.ndarray:
            return _REBUILD, self._tensor_args(obj)
        if type(obj) not in _PLAIN and obj is not collections.OrderedDict:  # a numpy scalar, a tensor, ...
            raise TypeError(f"torchfile writes plain data and numpy arrays, not a {type(obj).__name__}")
        return NotImplemented

    def _tensor_args(self, arr: np.ndarray) -> tuple:
        dtype = arr.dtype.newbyteorder("=")  # either byte order in memory: the same file
        if dtype not in STORAGES:
            raise TypeError(f"torchfile writes no {arr.dtype} arrays; allowed: {', '.join(map(str, STORAGES))}")
        data = np.ascontiguousarray(arr, dtype=dtype.newbyteorder("<")).tobytes()
        # as torch numbers storages: in the order they are first pickled, from "0"
        storage = _Storage(("storage", _STORAGE_NAMES[dtype], str(len(self.storages)), "cpu", arr.size), data)
        self.storages.append(storage)
        shape = tuple(int(n) for n in arr.shape)
        return storage, 0, shape, contiguous_strides(shape), False, collections.OrderedDict()


def contiguous_strides(shape: tuple[int, ...]) -> tuple[int, ...]:
    """A contiguous tensor's strides in elements, as torch computes them (a dimension of
    size 0 counts as 1)."""
    strides, step = [], 1
    for n in reversed(shape):
        strides.append(step)
        step *= max(n, 1)
    return tuple(reversed(strides))


def data_pkl(obj) -> tuple[bytes, list[bytes]]:
    """The archive's data.pkl for `obj`, and the data of its storages by key."""
    buf = io.BytesIO()
    pickler = _Pickler(buf)
    pickler.dump(obj)
    return buf.getvalue(), [s.data for s in pickler.storages]


def _write_aligned(z: zipfile.ZipFile, name: str, data: bytes) -> None:
    """One stored entry whose data starts at a multiple of ALIGNMENT in the file, padded
    with an extra field in its local header as torch pads it."""
    info = zipfile.ZipInfo(name, date_time=_DATE)
    info.compress_type = zipfile.ZIP_STORED
    info.create_system = 0  # not the writing platform's: the same bytes everywhere
    assert z.fp is not None  # an open ZipFile's file
    start = z.fp.tell() + 30 + len(name.encode("ascii"))  # where the data would start unpadded
    pad = -(start + 4) % ALIGNMENT
    info.extra = struct.pack("<HH", _PAD_ID, pad) + b"Z" * pad
    z.writestr(info, data)


def dumps(obj) -> bytes:
    """torch.save(obj)'s archive for plain data and numpy arrays (see the module docstring);
    TypeError for anything else."""
    pkl, storages = data_pkl(obj)
    records = [("data.pkl", pkl), (".format_version", b"1"), (".storage_alignment", str(ALIGNMENT).encode()),
               ("byteorder", b"little")]
    records += [(f"data/{k}", data) for k, data in enumerate(storages)]
    records.append(("version", b"3\n"))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        for name, data in records:
            _write_aligned(z, f"{ARCHIVE}/{name}", data)
    return buf.getvalue()


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------
# The opcodes of protocol 2 for plain data (what torch.save and `dumps` write); a file with
# any other (BUILD, INST, OBJ, NEWOBJ, EXT*, STACK_GLOBAL, ...) is refused.
_OPCODES = {getattr(pickle, name)[0] for name in (
    "PROTO", "STOP", "MARK", "NONE", "NEWTRUE", "NEWFALSE",
    "BININT", "BININT1", "BININT2", "LONG1", "LONG4", "BINFLOAT", "BINUNICODE",
    "EMPTY_TUPLE", "TUPLE", "TUPLE1", "TUPLE2", "TUPLE3", "EMPTY_LIST", "APPEND", "APPENDS",
    "EMPTY_DICT", "SETITEM", "SETITEMS", "BINPUT", "LONG_BINPUT", "BINGET", "LONG_BINGET",
    "GLOBAL", "REDUCE", "BINPERSID")}
_STORAGE_DTYPES = {name: dt for dt, name in STORAGES.items()}


class _Loaded:
    """One storage read from the archive: its dtype and data (a flat array of its own)."""

    def __init__(self, array: np.ndarray):
        self.array = array


def _rebuild_tensor(storage, offset, size, stride, requires_grad, hooks, metadata=None) -> np.ndarray:
    """torch._utils._rebuild_tensor_v2 of a tensor as our writers save it: the whole of its
    own storage, contiguous, offset 0, no autograd state (check_tensor's rules for
    torch.load's tensors); anything else, a view of a larger storage among it, is refused."""
    if type(storage) is not _Loaded:
        raise ValueError("a tensor without a storage of the archive")
    if not (type(size) is tuple and all(type(n) is int and n >= 0 for n in size)):
        raise ValueError("a tensor whose size is not a tuple of sizes")
    numel = math.prod(size)  # exact: no overflow to match a storage's size by accident
    if offset != 0 or stride != contiguous_strides(size) or numel != storage.array.size:
        raise ValueError(f"a {size} tensor stored in {storage.array.size} elements at offset {offset!r}, "
                         f"strides {stride!r}; expected exactly its own contiguous data")
    if requires_grad is not False or type(hooks) is not collections.OrderedDict or hooks or metadata:
        raise ValueError("a tensor with autograd state (requires_grad, hooks or metadata)")
    return storage.array.reshape(size).copy()  # its own memory: storages may be shared


_GLOBALS = {("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor, ("collections", "OrderedDict"): collections.OrderedDict}
_GLOBALS.update({("torch", name.name): name for name in _STORAGE_NAMES.values()})


class _Unpickler(pickle._Unpickler):  # pure Python: its dispatch table is a dict we may restrict
    dispatch = {k: v for k, v in pickle._Unpickler.dispatch.items() if k in _OPCODES}

    def __init__(self, file, record, byteorder: str):
        super().__init__(file)
        self.record, self.order = record, byteorder
        self.storages: dict[str, _Loaded] = {}

    def find_class(self, module, name):
        try:
            return _GLOBALS[(module, name)]
        except (KeyError, TypeError):
            raise ValueError(f"the global {str(module)[:40]!r}.{str(name)[:40]!r} is not plain data") from None

    def persistent_load(self, pid):
        if not (type(pid) is tuple and len(pid) == 5 and pid[0] == "storage" and type(pid[1]) is _Name
                and type(pid[2]) is str and pid[3] == "cpu" and type(pid[4]) is int and pid[4] >= 0):
            raise ValueError(f"a storage {ascii(pid)[:80]}; expected a CPU storage of this archive")
        _, kind, key, _, numel = pid
        if key not in self.storages:
            dtype = _STORAGE_DTYPES[kind.name]
            data = self.record(f"data/{key}")
            if len(data) != numel * dtype.itemsize:
                raise ValueError(f"storage {key[:20]!r} holds {len(data)} bytes, not {numel} {dtype} elements")
            self.storages[key] = _Loaded(np.frombuffer(data, dtype.newbyteorder(self.order)).astype(dtype))
        return self.storages[key]


def loads(data: bytes):
    """The plain data of a torch.save archive (`dumps`' or torch's), tensors as numpy arrays
    of their native byte order; ValueError for anything but what the module docstring
    allows. The caller bounds the archive (formats.check_torch_zip: stored entries, sizes
    within the file)."""
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        infos = z.infolist()
        if not infos or "/" not in infos[0].filename:
            raise ValueError("not a torch.save archive")
        prefix = infos[0].filename.split("/", 1)[0]  # torch reads the first record's directory
        sizes = {i.filename: i.file_size for i in infos}

        def record(name: str) -> bytes:
            full = f"{prefix}/{name}"
            if full not in sizes:
                raise ValueError(f"the archive has no record {name[:60]!r}")
            return z.read(full)

        order = record("byteorder").decode("ascii", "replace") if f"{prefix}/byteorder" in sizes else "little"
        if order not in ("little", "big"):
            raise ValueError(f"byte order {order[:20]!r}")
        unpickler = _Unpickler(io.BytesIO(record("data.pkl")), record, "<" if order == "little" else ">")
        try:
            return unpickler.load()
        except KeyError as exc:  # an opcode not in the restricted dispatch table
            raise ValueError(f"a pickle opcode outside plain data ({exc})") from None
