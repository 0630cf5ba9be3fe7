//! Where a Cartpole-Move bundle's certificate says "safe": `Z_β` along the track at rest.
//!
//! For each cart position x (pole upright, at rest) prints `Z_β(s, a)` for the shield action
//! `a_h = π_h(s)` and for full force either way, in certificate units (100·h). Negative is safe
//! at the bundle's evaluation threshold 0. The constraint rows are `|x| ≤ 0.9`, `|θ| ≤ 0.2`, so
//! a faithful certificate rises towards 0 as x nears ±0.9 from inside.
//!
//! Run: `cargo run --release -p firmware-sim --example certificate_along_track -- weights/X.bin`

use shield_core::Bundle;

fn main() -> Result<(), String> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "weights/cartpole-move.bin".into());
    let bytes = std::fs::read(&path).map_err(|e| format!("{path}: {e}"))?;
    let bundle = Bundle::parse(&bytes).map_err(|e| format!("{path}: {e}"))?;
    if bundle.header().task.as_str() != "cartpole-move" {
        return Err(format!(
            "{path}: a bundle for {}, not cartpole-move",
            bundle.header().task
        ));
    }
    println!("{path}: Z_beta at rest (theta = x_dot = theta_dot = 0), certificate units\n");
    println!("| x | a_h | Z_beta(a_h) | Z_beta(a = -1) | Z_beta(a = +1) |");
    println!("| ---: | ---: | ---: | ---: | ---: |");
    for i in -10..=10 {
        let x = i as f32 * 0.1;
        let obs = [x, 0.0, 0.0, 0.0];
        let mut a_h = [0.0f32];
        bundle
            .shield_action(&obs, &mut a_h)
            .map_err(|e| format!("{path}: {e}"))?;
        let z = |a: f32| {
            bundle
                .z_beta(&obs, &[a])
                .map_err(|e| format!("{path}: {e}"))
        };
        println!(
            "| {x:+.1} | {:+.2} | {:+.2} | {:+.2} | {:+.2} |",
            a_h[0],
            z(a_h[0])?,
            z(-1.0)?,
            z(1.0)?
        );
    }
    Ok(())
}
