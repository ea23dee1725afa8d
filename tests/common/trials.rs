//! Tests that need an outside tool (the glTF-Validator, Blender, Mitsuba), run by libtest-mimic so
//! that a missing tool shows as *ignored* in the summary instead of as a pass. In CI
//! (`CI` set, as `.ci/run` does) a missing tool is never ignored: the test runs and fails.

use libtest_mimic::{Arguments, Trial};

/// A tool some tests need, and whether it is installed here.
pub struct Tool {
    /// What to install, and how (said when its tests are ignored or fail).
    pub what: &'static str,
    /// Whether it was found.
    pub found: bool,
}

/// One test: its name, the tool it needs, its body (panics on failure).
pub type Check = (&'static str, &'static Tool, fn());

/// Runs the checks with the command line's filters and options; exits with libtest's status.
pub fn run(checks: Vec<Check>) -> ! {
    let args = Arguments::from_args();
    let ci = std::env::var_os("CI").is_some();
    let mut said = std::collections::BTreeSet::new();
    let trials = checks
        .into_iter()
        .map(|(name, tool, body)| {
            if !tool.found && !ci && said.insert(tool.what) {
                eprintln!("ignored: the tests that need {} (not installed; .ci/run installs it)", tool.what);
            }
            Trial::test(name, move || {
                if !tool.found {
                    return Err(format!("{} is required (.ci/run installs it)", tool.what).into());
                }
                body();
                Ok(())
            })
            .with_ignored_flag(!tool.found && !ci)
        })
        .collect();
    libtest_mimic::run(&args, trials).exit()
}
