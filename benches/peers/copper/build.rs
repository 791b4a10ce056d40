//! What every copper application's build script does: tells copper's log macros where to keep
//! their string index (`LOG_INDEX_DIR`) and which features the crate is built with.

fn main() {
    cu29_build::setup();
}
