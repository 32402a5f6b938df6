//! Checks `rmc_learners::nn::tanh` and `rmc_learners::nn::tanh_slice` against the platform's
//! `f32::tanh` on every one of the 2³² `f32` bit patterns and prints what differed:
//! `tanh_exhaustive` (a minute or so on one core). On glibc up to 2.40 (whose `tanhf` is
//! fdlibm's) every result must have the same bits; the tests check a sample on every run.

fn main() {
    let start = std::time::Instant::now();
    let (mut same, mut differ) = ([0u64; 2], [0u64; 2]);
    let mut first = Vec::new();
    let mut buf = vec![0.0f32; 1 << 16];
    for block in 0..(1u64 << 16) {
        let base = (block << 16) as u32;
        for (i, x) in buf.iter_mut().enumerate() {
            *x = f32::from_bits(base + i as u32);
        }
        rmc_learners::nn::tanh_slice(&mut buf);
        for (i, &sliced) in buf.iter().enumerate() {
            let x = f32::from_bits(base + i as u32);
            let want = x.tanh().to_bits();
            for (which, got) in
                [rmc_learners::nn::tanh(x).to_bits(), sliced.to_bits()].into_iter().enumerate()
            {
                if got == want {
                    same[which] += 1;
                } else {
                    differ[which] += 1;
                    if first.len() < 10 {
                        first.push(format!(
                            "{} of {:#010x} ({x:e}): {got:#010x} against {want:#010x}",
                            ["tanh", "tanh_slice"][which],
                            x.to_bits()
                        ));
                    }
                }
            }
        }
    }
    for (which, name) in ["tanh", "tanh_slice"].iter().enumerate() {
        println!(
            "{name}: {} of 4294967296 inputs give the bits of f32::tanh, {} differ",
            same[which], differ[which]
        );
    }
    println!("{:.1} s", start.elapsed().as_secs_f64());
    for line in &first {
        println!("  {line}");
    }
    if differ.iter().any(|&d| d > 0) {
        std::process::exit(1);
    }
}
