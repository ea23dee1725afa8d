//! The process's memory: its peak and current resident set, read from /proc, and the allocator
//! settings that keep stage buffers from staying in the heap once a stage lets them go.

/// Peak resident set size of this process (VmHWM) in MiB, where /proc tells it: the highest
/// reading so far in this process (like VmHWM itself, it never goes down). The kernel's own high-water mark trails a peak that the resident set leaves
/// again (its counters are summed per CPU lazily; measured up to 0.3 MiB below a reading taken at
/// the peak), so a later reading may come out lower than an earlier one.
pub fn peak_memory_mib() -> Option<f64> {
    static HIGHEST: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let now = proc_status_mib("VmHWM:")?;
    // Non-negative f64s order like their bits.
    let before = HIGHEST.fetch_max(now.to_bits(), std::sync::atomic::Ordering::Relaxed);
    Some(now.max(f64::from_bits(before)))
}

/// Resident set size of this process now (VmRSS) in MiB, where /proc tells it.
pub fn current_memory_mib() -> Option<f64> {
    proc_status_mib("VmRSS:")
}

/// Hands memory the allocator holds free back to the system (glibc keeps freed small blocks in its
/// heap, where a later large allocation cannot reuse them: without this, memory let go between
/// stages would still count towards the peak when the next stage allocates). Elsewhere a no-op.
pub fn return_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks the allocator's own free lists.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Texels from which a bake fixes the allocator's mmap threshold ([`large_buffers_to_system`]).
pub const LARGE_BAKE_TEXELS: usize = 1 << 18;

/// Makes every allocation of 4 MiB or more its own mapping, returned to the system when freed.
/// glibc raises its mmap threshold to the largest mapped block freed (up to 32 MiB); after a
/// level's first stage buffers are let go, the next ones come from the heap and stay in it, and
/// the peak grows by what they held (pandora at 918k texels: 440 MiB against 416 with the
/// threshold fixed, the same time). A small bake keeps glibc's default: fresh mappings cost page
/// faults that weigh on a 40 ms re-bake. Elsewhere a no-op.
pub fn large_buffers_to_system() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets one of the allocator's tunables.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 4 << 20);
    }
}

fn proc_status_mib(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}
