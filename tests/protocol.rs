//! Protocol automata: validation of shipped and broken files, engine runs over the network.

use flotilla::protocol::validate::{default_manoeuvres, validate_file, validate_files, validate_str};
use std::path::Path;

const STATIONARY: &str = "automata/docking/stationary.ron";
const MOVING: &str = "automata/docking/moving.ron";

#[test]
fn shipped_automata_validate_cleanly() {
    let r = validate_files(&[STATIONARY, MOVING]);
    for f in r.errors.iter().chain(&r.warnings) {
        eprintln!("{f}");
    }
    assert!(r.errors.is_empty(), "{} errors", r.errors.len());
    assert!(r.warnings.is_empty(), "{} warnings", r.warnings.len());
    assert_eq!(r.exit_code(), 0);
    let (c, _) = validate_file(Path::new(MOVING), &default_manoeuvres());
    let (_, c) = c.unwrap();
    assert_eq!(c.states, ["Indep", "Wait", "Approach", "Join", "Coord", "Abort"]);
    let _ = validate_str;
}
