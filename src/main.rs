//! The `flotilla` command line.
fn main() {
    println!("flotilla");
}
