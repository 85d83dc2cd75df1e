//! CPU time and memory of this process from /proc (Linux).

/// CPU seconds (user + system) of this process so far.
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    parse_cpu_ticks(&stat).map(|t| t as f64 / clock_ticks())
}

fn clock_ticks() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

/// utime + stime (fields 14 and 15) of a `/proc/PID/stat` line. The command
/// name may hold spaces and parentheses, so fields count from the last `)`.
pub fn parse_cpu_ticks(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    let mut f = rest.split_whitespace().skip(11);
    let utime: u64 = f.next()?.parse().ok()?;
    let stime: u64 = f.next()?.parse().ok()?;
    Some(utime + stime)
}

/// A `kB` line of `/proc/PID/status` (`VmRSS`, `VmHWM`), in MiB.
pub fn parse_status_mb(status: &str, key: &str) -> Option<f64> {
    status.lines().find_map(|l| {
        let v = l.strip_prefix(key)?.strip_prefix(':')?;
        let kb: f64 = v.trim().strip_suffix("kB")?.trim().parse().ok()?;
        Some(kb / 1024.0)
    })
}

/// Resident and peak resident memory of this process, MiB.
pub fn memory_mb() -> (Option<f64>, Option<f64>) {
    match std::fs::read_to_string("/proc/self/status") {
        Ok(s) => (parse_status_mb(&s, "VmRSS"), parse_status_mb(&s, "VmHWM")),
        Err(_) => (None, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_ticks_skip_a_name_with_spaces_and_parens() {
        let line = "4242 (halo (x) y) S 1 4242 4242 0 -1 4194304 100 0 0 0 250 50 0 0 20 0 9 0";
        assert_eq!(parse_cpu_ticks(line), Some(300));
        assert_eq!(parse_cpu_ticks("garbage"), None);
    }

    #[test]
    fn status_lines_in_mib() {
        let s = "Name:\thalo\nVmHWM:\t  204800 kB\nVmRSS:\t  102400 kB\n";
        assert_eq!(parse_status_mb(s, "VmRSS"), Some(100.0));
        assert_eq!(parse_status_mb(s, "VmHWM"), Some(200.0));
        assert_eq!(parse_status_mb(s, "VmSwap"), None);
    }

    #[test]
    fn this_process_is_measurable() {
        assert!(cpu_seconds().is_some());
        assert!(memory_mb().0.is_some_and(|m| m > 0.0));
    }
}
