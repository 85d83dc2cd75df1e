//! Companion-computer vitals for ONBOARD_COMPUTER_STATUS, read from /proc and
//! /sys into fixed buffers (1 Hz; unreadable values are reported as invalid).

use std::io::Read;
use std::path::PathBuf;

pub const MAX_CORES: usize = 8;
pub const MAX_TEMPS: usize = 8;

/// One reading. `None` / `u8::MAX` / `i8::MAX` mean "not readable".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vitals {
    pub uptime_ms: u32,
    /// Whole-machine CPU load since the last reading, percent.
    pub cpu_combined: u8,
    pub cpu_cores: [u8; MAX_CORES],
    pub ram_used_mib: u32,
    pub ram_total_mib: u32,
    pub temps_c: [i8; MAX_TEMPS],
}

#[derive(Debug, Clone, Copy, Default)]
struct CpuTimes {
    busy: u64,
    total: u64,
}

/// Keeps the previous /proc/stat sample so load is a rate, not a since-boot average.
#[derive(Debug)]
pub struct SysInfo {
    thermal: Vec<PathBuf>,
    prev: [CpuTimes; MAX_CORES + 1],
}

impl Default for SysInfo {
    fn default() -> Self {
        Self::new()
    }
}

impl SysInfo {
    pub fn new() -> Self {
        // Discover thermal zones once; the readings later touch only these paths.
        let mut thermal: Vec<PathBuf> = std::fs::read_dir("/sys/class/thermal")
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .map(|e| e.path().join("temp"))
                    .filter(|p| p.exists())
                    .collect()
            })
            .unwrap_or_default();
        thermal.sort();
        thermal.truncate(MAX_TEMPS);
        Self {
            thermal,
            prev: [CpuTimes::default(); MAX_CORES + 1],
        }
    }

    pub fn read(&mut self) -> Vitals {
        let mut buf = [0u8; 8192];
        let mut v = Vitals {
            uptime_ms: u32::MAX,
            cpu_combined: u8::MAX,
            cpu_cores: [u8::MAX; MAX_CORES],
            ram_used_mib: u32::MAX,
            ram_total_mib: u32::MAX,
            temps_c: [i8::MAX; MAX_TEMPS],
        };
        if let Some(text) = read_into("/proc/uptime", &mut buf) {
            if let Some(secs) = text
                .split_whitespace()
                .next()
                .and_then(|s| s.parse::<f64>().ok())
            {
                v.uptime_ms = (secs * 1000.0).min(f64::from(u32::MAX)) as u32;
            }
        }
        if let Some(text) = read_into("/proc/stat", &mut buf) {
            self.cpu(text, &mut v);
        }
        if let Some(text) = read_into("/proc/meminfo", &mut buf) {
            let (total, avail) = meminfo(text);
            if let (Some(t), Some(a)) = (total, avail) {
                v.ram_total_mib = u32::try_from(t / 1024).unwrap_or(u32::MAX);
                v.ram_used_mib = u32::try_from(t.saturating_sub(a) / 1024).unwrap_or(u32::MAX);
            }
        }
        for (i, p) in self.thermal.iter().enumerate() {
            let mut small = [0u8; 32];
            if let Some(milli) = read_into(p, &mut small).and_then(|t| t.trim().parse::<i64>().ok())
            {
                v.temps_c[i] = (milli / 1000).clamp(-128, 126) as i8;
            }
        }
        v
    }

    fn cpu(&mut self, text: &str, v: &mut Vitals) {
        for line in text.lines().take(MAX_CORES + 1) {
            let Some(rest) = line.strip_prefix("cpu") else {
                break;
            };
            let (slot, fields) = match rest.split_once(' ') {
                Some(("", f)) => (0, f),
                Some((n, f)) => match n.parse::<usize>() {
                    Ok(i) if i < MAX_CORES => (i + 1, f),
                    _ => continue,
                },
                None => continue,
            };
            let Some(now) = cpu_times(fields) else {
                continue;
            };
            let prev = self.prev[slot];
            self.prev[slot] = now;
            let dt = now.total.saturating_sub(prev.total);
            if prev.total == 0 || dt == 0 {
                continue;
            }
            let pct = (now.busy.saturating_sub(prev.busy) * 100 / dt).min(100) as u8;
            if slot == 0 {
                v.cpu_combined = pct;
            } else {
                v.cpu_cores[slot - 1] = pct;
            }
        }
    }
}

fn read_into<P: AsRef<std::path::Path>>(path: P, buf: &mut [u8]) -> Option<&str> {
    let mut f = std::fs::File::open(path).ok()?;
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(_) => return None,
        }
    }
    // A cut in the middle of a multi-byte char only loses the tail we do not parse.
    match std::str::from_utf8(&buf[..n]) {
        Ok(s) => Some(s),
        Err(e) => std::str::from_utf8(&buf[..e.valid_up_to()]).ok(),
    }
}

/// user nice system idle iowait irq softirq steal: idle + iowait are not busy.
fn cpu_times(fields: &str) -> Option<CpuTimes> {
    let mut total = 0u64;
    let mut idle = 0u64;
    for (i, f) in fields.split_whitespace().take(8).enumerate() {
        let x: u64 = f.parse().ok()?;
        total += x;
        if i == 3 || i == 4 {
            idle += x;
        }
    }
    Some(CpuTimes {
        busy: total - idle,
        total,
    })
}

/// (MemTotal, MemAvailable) in KiB.
fn meminfo(text: &str) -> (Option<u64>, Option<u64>) {
    let kib = |l: &str| {
        l.split_whitespace()
            .nth(1)
            .and_then(|s| s.parse::<u64>().ok())
    };
    let mut total = None;
    let mut avail = None;
    for l in text.lines() {
        if l.starts_with("MemTotal:") {
            total = kib(l);
        } else if l.starts_with("MemAvailable:") {
            avail = kib(l);
        }
    }
    (total, avail)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_cpu_and_memory() {
        let t = cpu_times(" 10 0 10 70 10 0 0 0 0 0").unwrap();
        assert_eq!((t.busy, t.total), (20, 100));
        let (tot, av) = meminfo("MemTotal:  2048 kB\nMemFree: 1 kB\nMemAvailable: 1024 kB\n");
        assert_eq!((tot, av), (Some(2048), Some(1024)));
    }

    #[test]
    fn load_is_a_rate_between_samples() {
        let mut s = SysInfo {
            thermal: Vec::new(),
            prev: [CpuTimes::default(); MAX_CORES + 1],
        };
        let mut v = s.read();
        s.cpu(
            "cpu  100 0 0 900 0 0 0 0\ncpu0 100 0 0 900 0 0 0 0\n",
            &mut v,
        );
        s.cpu(
            "cpu  150 0 0 950 0 0 0 0\ncpu0 200 0 0 900 0 0 0 0\n",
            &mut v,
        );
        assert_eq!(v.cpu_combined, 50);
        assert_eq!(v.cpu_cores[0], 100);
    }

    #[test]
    fn reads_this_machine() {
        let mut s = SysInfo::new();
        let v = s.read();
        assert!(v.uptime_ms > 0 && v.uptime_ms != u32::MAX);
        assert!(v.ram_total_mib > 0 && v.ram_total_mib != u32::MAX);
        assert!(v.ram_used_mib <= v.ram_total_mib);
    }
}
