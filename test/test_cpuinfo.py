"""Reading /proc/cpuinfo (``tartanvo_ros.cpuinfo``)."""
from __future__ import annotations

from tartanvo_ros.cpuinfo import CpuInfo, cpu_info


def test_cpu_info_takes_the_first_processors_fields_and_the_last_clock(tmp_path) -> None:
    path = tmp_path / "cpuinfo"
    path.write_text(
        "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\ncpu MHz\t\t: 2596.096\nflags\t\t: fpu avx2 avx512f\n\n"
        "processor\t: 1\nvendor_id\t: Other\nmodel name\t: Other\ncpu MHz\t\t: 2600.5\nflags\t\t: fpu\n"
    )
    assert cpu_info(str(path)) == CpuInfo("AuthenticAMD", "AMD EPYC", frozenset({"fpu", "avx2", "avx512f"}), 2600.5)
    assert cpu_info(str(tmp_path / "missing")) == CpuInfo()
