"""A host function as a named XLA FFI target: `jax.pure_callback`'s job, in a form the persistent
compilation cache can store.

Why: jax never writes a program with host callbacks to the persistent cache (jax/_src/compiler.py,
"Not writing persistent cache entry ... because it uses host callbacks"): a pure_callback is baked
into the program as a pointer to a Python object of this process. So every process compiled the
native-physics programs afresh (issue 49: 13.3 s for the default run with a warm cache against
14.0 s cold). A custom call is named in the program instead, and resolved by name when the
program runs, so a cached program runs in a later process that registered the same name.

The handler is a ctypes function with XLA's FFI calling convention (xla/ffi/api/c_api.h, version
0.x): `XLA_FFI_Error* handler(XLA_FFI_CallFrame*)`. It answers XLA's metadata query, ignores the
stages before execution, and on execution wraps the argument and result buffers as NumPy arrays
(no copy) and calls the Python function, which fills the results in place. No compiler needed.

    target = register("netaif_native_step_<key>", host_fn)   # host_fn(args, results) -> None
    outputs = jax.ffi.ffi_call(target, result_shapes, vmap_method="broadcast_all")(*inputs)

Errors: an exception in `host_fn` becomes an XLA error (XLA_FFI_Error_Create, code INTERNAL) whose
message is the exception's, so the call that ran the program raises, as with pure_callback; the
traceback is printed to stderr first, since only the message crosses into XLA.
"""

from __future__ import annotations

import ctypes
import sys
import traceback
from typing import Callable, Dict, List

import numpy as np

# --- c_api.h structures (the fields used here; the leading struct_size is the ABI's check) ----------


class _ExtensionBase(ctypes.Structure):
    pass


_ExtensionBase._fields_ = [("struct_size", ctypes.c_size_t), ("type", ctypes.c_int),
                           ("next", ctypes.POINTER(_ExtensionBase))]


class _ApiVersion(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.POINTER(_ExtensionBase)),
                ("major_version", ctypes.c_int), ("minor_version", ctypes.c_int)]


class _Metadata(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("api_version", _ApiVersion), ("traits", ctypes.c_uint32),
                ("state_type_id", ctypes.c_int64)]


class _MetadataExtension(ctypes.Structure):
    _fields_ = [("extension_base", _ExtensionBase), ("metadata", ctypes.POINTER(_Metadata))]


class _Buffer(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.POINTER(_ExtensionBase)),
                ("dtype", ctypes.c_int), ("data", ctypes.c_void_p), ("rank", ctypes.c_int64),
                ("dims", ctypes.POINTER(ctypes.c_int64))]


class _Args(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.POINTER(_ExtensionBase)),
                ("size", ctypes.c_int64), ("types", ctypes.POINTER(ctypes.c_int)),
                ("args", ctypes.POINTER(ctypes.c_void_p))]


class _ErrorCreateArgs(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.POINTER(_ExtensionBase)),
                ("message", ctypes.c_char_p), ("errc", ctypes.c_int)]


_ERROR_CREATE = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.POINTER(_ErrorCreateArgs))


class _Api(ctypes.Structure):           # its head: the version, then XLA_FFI_Error_Create first of the functions
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.POINTER(_ExtensionBase)),
                ("api_version", _ApiVersion), ("internal_api", ctypes.c_void_p), ("error_create", _ERROR_CREATE)]


class _CallFrame(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.POINTER(_ExtensionBase)),
                ("api", ctypes.c_void_p), ("ctx", ctypes.c_void_p), ("stage", ctypes.c_int),
                ("args", _Args), ("rets", _Args), ("attrs", _Args), ("future", ctypes.c_void_p)]


_EXTENSION_METADATA = 1
_ERROR_INTERNAL = 13
_STAGE_EXECUTE = 3
_API_MAJOR, _API_MINOR = 0, 1          # what this handler was written against (c_api.h 0.x)
_DTYPES = {1: np.bool_, 2: np.int8, 3: np.int16, 4: np.int32, 5: np.int64, 6: np.uint8, 7: np.uint16,
           8: np.uint32, 9: np.uint64, 10: np.float16, 11: np.float32, 12: np.float64}
_HANDLER = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.POINTER(_CallFrame))

_registered: Dict[str, object] = {}    # name -> the ctypes handler (kept alive: XLA holds its address)
_functions: Dict[str, Callable] = {}


def _arrays(block: _Args) -> List[np.ndarray]:
    out = []
    for i in range(block.size):
        buf = ctypes.cast(block.args[i], ctypes.POINTER(_Buffer)).contents
        shape = tuple(buf.dims[d] for d in range(buf.rank))
        dtype = np.dtype(_DTYPES[buf.dtype])
        n_bytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if n_bytes == 0:
            out.append(np.zeros(shape, dtype))
            continue
        raw = (ctypes.c_char * n_bytes).from_address(buf.data)
        out.append(np.frombuffer(raw, dtype=dtype).reshape(shape))
    return out


def _make_handler(name: str):
    def handler(frame_ptr):
        frame = frame_ptr.contents
        ext = frame.extension_start
        if ext and ext.contents.type == _EXTENSION_METADATA:   # XLA asks which API version this speaks
            meta = ctypes.cast(ext, ctypes.POINTER(_MetadataExtension)).contents.metadata.contents
            meta.api_version.major_version, meta.api_version.minor_version = _API_MAJOR, _API_MINOR
            meta.traits = 0
            return None
        if frame.stage != _STAGE_EXECUTE:
            return None
        try:
            _functions[name](_arrays(frame.args), _arrays(frame.rets))
        except BaseException as error:                          # noqa: BLE001 (no exception may cross into XLA)
            print(f"[{name}] host function failed:", file=sys.stderr)
            traceback.print_exc()
            message = f"{name}: {type(error).__name__}: {error}".encode()
            args = _ErrorCreateArgs(ctypes.sizeof(_ErrorCreateArgs), None, message, _ERROR_INTERNAL)
            api = ctypes.cast(frame.api, ctypes.POINTER(_Api)).contents
            return api.error_create(ctypes.byref(args))        # XLA copies the message and owns the error
        return None
    return _HANDLER(handler)


def register(name: str, host_fn: Callable[[List[np.ndarray], List[np.ndarray]], None]) -> str:
    """Registers `host_fn(args, results)` as the CPU FFI target `name` and returns the name.

    args: the call's inputs as read-only NumPy arrays (each with the batch dims a vmap added in
    front, as pure_callback's broadcast_all gives them); results: the outputs, to be filled in
    place. Registering a name again keeps the first function (the name must say what it does)."""
    import jax
    if name not in _registered:
        _functions[name] = host_fn
        handler = _make_handler(name)
        _registered[name] = handler
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(handler), platform="cpu")
    return name
