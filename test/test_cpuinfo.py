"""Reading /proc/cpuinfo (``tartanvo_ros.cpuinfo``)."""
from __future__ import annotations

from tartanvo_ros.cpuinfo import CpuInfo, CpuTimes, cpu_info, cpu_times, steal_percent


def test_cpu_info_takes_the_first_processors_fields_and_the_last_clock(tmp_path) -> None:
    path = tmp_path / "cpuinfo"
    path.write_text(
        "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\ncpu MHz\t\t: 2596.096\nflags\t\t: fpu avx2 avx512f\n\n"
        "processor\t: 1\nvendor_id\t: Other\nmodel name\t: Other\ncpu MHz\t\t: 2600.5\nflags\t\t: fpu\n"
    )
    assert cpu_info(str(path)) == CpuInfo("AuthenticAMD", "AMD EPYC", frozenset({"fpu", "avx2", "avx512f"}), 2600.5)
    assert cpu_info(str(tmp_path / "missing")) == CpuInfo()


def test_cpu_times_reads_busy_and_steal_ticks_of_the_cpu_line(tmp_path) -> None:
    path = tmp_path / "stat"
    # user nice system idle iowait irq softirq steal guest guest_nice
    path.write_text("cpu  100 2 30 900 7 4 5 60 11 0\ncpu0 50 1 15 450 3 2 2 30 5 0\n")
    assert cpu_times(str(path)) == CpuTimes(busy=100 + 2 + 30 + 4 + 5, steal=60)
    assert cpu_times(str(tmp_path / "missing")) is None
    path.write_text("intr 1 2 3\n")
    assert cpu_times(str(path)) is None
    path.write_text("cpu  1 2 3\n")  # too short to hold steal
    assert cpu_times(str(path)) is None


def test_steal_percent_is_stolen_over_wanted_time_between_two_samples() -> None:
    assert steal_percent(CpuTimes(100, 10), CpuTimes(175, 35)) == 25.0
    assert steal_percent(CpuTimes(100, 10), CpuTimes(200, 10)) == 0.0
    assert steal_percent(CpuTimes(100, 10), CpuTimes(100, 10)) is None  # no tick in between
    assert steal_percent(None, CpuTimes(1, 1)) is None
    assert steal_percent(CpuTimes(100, 10), CpuTimes(90, 10)) is None  # counters went backwards: not the same boot
