"""udf_lib.machine: the CPU's description, from an injected /proc/cpuinfo text (never from the
machine's own features, so that the tests give the same answer on any CPU)."""
from __future__ import annotations

from udf_lib import machine
from udf_lib.cli import main

AVX2_ONLY = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse2 avx avx2 fma
processor\t: 1
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse2 avx avx2 fma
"""
SAPPHIRE = """processor\t: 0
model name\t: Intel(R) Xeon(R) Platinum 8481C
flags\t\t: avx2 avx512f avx512bw avx512_bf16 amx_bf16 amx_tile
"""


def test_parse_cpuinfo():
    assert machine.parse_cpuinfo(AVX2_ONLY) == ("AMD EPYC 7B13", {"fpu", "sse2", "avx", "avx2",
                                                                  "fma"})
    model, flags = machine.parse_cpuinfo(SAPPHIRE)
    assert model.startswith("Intel") and "amx_tile" in flags
    assert machine.parse_cpuinfo("") == ("", set())


def test_description_from_injected_cpuinfo(tmp_path, monkeypatch):
    for text, avx512, amx in ((AVX2_ONLY, False, False), (SAPPHIRE, True, True)):
        path = tmp_path / "cpuinfo"
        path.write_text(text)
        monkeypatch.setattr(machine, "_CPUINFO", path)
        d = machine.cpu_description()
        assert d["avx2"] and d["avx512"] is avx512 and d["amx"] is amx
        assert d["avx512_bf16"] is avx512 and isinstance(d["native_bf16"], bool)
    monkeypatch.setattr(machine, "_CPUINFO", tmp_path / "missing")
    assert machine.cpu_description()["avx2"] is False       # no cpuinfo: nothing claimed


def test_info_names_the_cpu_features(capsys, tmp_path, monkeypatch):
    path = tmp_path / "cpuinfo"
    path.write_text(AVX2_ONLY)
    monkeypatch.setattr(machine, "_CPUINFO", path)
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "AMD EPYC 7B13" in out and "avx2 yes, avx512 no" in out and "cpu bf16 units" in out
