//! Where the recorded JIGSAWS trials are: `FULCRUM_JIGSAWS_DIR`, or `shared/data/jigsaws` beside
//! the repository. The tests that read them are `#[ignore]`d, so that a clone without the data
//! reports them as ignored instead of passing them; `scripts/test` runs them (`-- --ignored`) when
//! the data is there, and there they fail if a file is missing.

use std::path::PathBuf;

/// The path of a recorded trial; panics, naming where it looked, when the file is not there.
pub fn recorded(file: &str) -> PathBuf {
    let dir = std::env::var_os("FULCRUM_JIGSAWS_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/jigsaws"), PathBuf::from);
    let path = dir.join(file);
    assert!(
        path.exists(),
        "{} is not there: set FULCRUM_JIGSAWS_DIR to the folder of the recorded trials",
        path.display()
    );
    path
}
