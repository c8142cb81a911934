//! `cargo run -p grasp-train --example tfevents -- DIR`: writes a few scalars as a TensorBoard
//! event file in DIR (to check the format with TensorBoard's own reader).

fn main() {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "tb-demo".into());
    let mut w =
        grasp_train::tboard::EventWriter::create(std::path::Path::new(&dir)).expect("create");
    for step in 0..5 {
        let s = step as f32;
        w.scalars(
            step,
            &[("train/loss", 1.0 / (1.0 + s)), ("val/accuracy", 0.1 * s)],
        )
        .expect("write");
    }
    println!("{}", w.path().display());
}
