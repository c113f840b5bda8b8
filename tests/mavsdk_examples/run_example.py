"""Run one stock MAVSDK-Python example with the gRPC ``mavsdk_grpc`` package, unmodified.

``python run_example.py EXAMPLE.py API_PORT GRPC_PORT``: the example's
``mavsdk`` imports resolve to ``mavsdk_grpc`` (the same API; that package
bundles its own ``mavsdk_server``), its connection URL is pointed at
``udpin://127.0.0.1:API_PORT`` and ``System()`` starts its server on
GRPC_PORT. Nothing else in the example changes.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

STOCK_URL = "udpin://0.0.0.0:14540"


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``mavsdk`` and ``mavsdk.*`` are ``mavsdk_grpc`` and ``mavsdk_grpc.*``."""

    def find_spec(self, name, path=None, target=None):  # noqa: ANN001, ANN201
        if name != "mavsdk" and not name.startswith("mavsdk."):
            return None
        return importlib.util.spec_from_loader(name, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        return importlib.import_module("mavsdk_grpc" + spec.name[len("mavsdk") :])

    def exec_module(self, module: ModuleType) -> None:
        return None


def main() -> None:
    example, api_port, grpc_port = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    source = example.read_text()
    assert STOCK_URL in source, f"{example.name} does not connect to {STOCK_URL}"
    source = source.replace(STOCK_URL, f"udpin://127.0.0.1:{api_port}")
    sys.meta_path.insert(0, _Alias())
    import mavsdk_grpc

    stock = mavsdk_grpc.System

    class System(stock):  # type: ignore[misc, valid-type]
        def __init__(self, mavsdk_server_address=None, port=grpc_port, **kwargs):  # noqa: ANN001
            super().__init__(mavsdk_server_address, port, **kwargs)

    mavsdk_grpc.System = System
    sys.argv = [str(example)]
    code = compile(source, str(example), "exec")
    exec(code, {"__name__": "__main__", "__file__": str(example)})


if __name__ == "__main__":
    main()
