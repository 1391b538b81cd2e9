//! What /proc says of a process: its CPU time and the processes below it.

/// User and system time of a process, s (None: gone); with `reaped`, also
/// what its children that it has waited for used (a restarted process's
/// earlier runs, under a supervisor).
pub fn cpu_seconds(pid: u32, reaped: bool) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let (_, rest) = stat.rsplit_once(')')?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // After the name: state is field 3, utime 14, stime 15, cutime 16 and
    // cstime 17 (1-based).
    let n = if reaped { 4 } else { 2 };
    let mut ticks = 0u64;
    for f in fields.get(11..11 + n)? {
        ticks += f.parse::<u64>().ok()?;
    }
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Some(ticks as f64 / hz)
}

/// A process and every process below it (from /proc's children lists),
/// the process first.
pub fn tree(pid: u32) -> Vec<u32> {
    let mut all = vec![pid];
    let mut i = 0;
    while i < all.len() {
        let p = all[i];
        let tasks = std::fs::read_dir(format!("/proc/{p}/task"))
            .into_iter()
            .flatten();
        for t in tasks.flatten() {
            let kids = std::fs::read_to_string(t.path().join("children")).unwrap_or_default();
            all.extend(
                kids.split_whitespace()
                    .filter_map(|k| k.parse::<u32>().ok()),
            );
        }
        i += 1;
    }
    all
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_has_cpu_time_and_a_child_is_in_its_tree() {
        let me = std::process::id();
        let mut child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        let t = tree(me);
        let found = t.contains(&child.id());
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(t[0], me);
        assert!(found, "{t:?} lacks {}", child.id());
        let own = cpu_seconds(me, false).unwrap();
        let with = cpu_seconds(me, true).unwrap();
        assert!(own >= 0.0 && with >= own, "{own} {with}");
        assert_eq!(cpu_seconds(u32::MAX, false), None);
    }
}
