//! The machine a result was made on, for captions and logs.

/// "<CPU model>, <n> cores" from /proc/cpuinfo (Linux), or "unknown machine, <n> cores".
pub fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(0, std::num::NonZero::get);
    let model = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|t| {
        t.lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_owned())
    });
    match model {
        Some(m) => format!("{m}, {cores} cores"),
        None => format!("unknown machine, {cores} cores"),
    }
}
