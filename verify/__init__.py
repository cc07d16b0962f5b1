"""verify: sound worst-case bounds and certificates for the component-wise sliding-mode controller.

Public API (imported on first use, so that ``python -m verify.bounds`` starts cleanly)
----------
load_spec, default_spec, parse_spec, SpecError, Spec   the design (:mod:`verify.spec`)
ArmModel                                               the symbolic arm (:mod:`verify.model`)
compute_bounds, box_of, evaluate, BOUND_NAMES          worst case over the box (:mod:`verify.bounds`)
certify                                                the whole sealed certificate (:mod:`verify.pipeline`)
write_certificate, load_certificate                    the file (:mod:`verify.certificate`)
"""

from importlib import import_module

_WHERE = {
    "ArmModel": "model",
    "BOUND_NAMES": "bounds",
    "box_of": "bounds",
    "compute_bounds": "bounds",
    "evaluate": "bounds",
    "certify": "pipeline",
    "load_certificate": "certificate",
    "write_certificate": "certificate",
    "Spec": "spec",
    "SpecError": "spec",
    "default_spec": "spec",
    "load_spec": "spec",
    "parse_spec": "spec",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module 'verify' has no attribute {name!r}")
