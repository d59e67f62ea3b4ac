//! `kpbev-tract-peer --model cnn.onnx --inputs DIR --frames N --repeat R --threads T`: runs the
//! exported CNN on tract for `benches/compare.py`, on the grids that script rendered for each
//! frame (`DIR/f<i>_g<j>.f32`: raw little-endian f32 in the model's input shape), and prints
//! `tract feed ms: ...` (the grids copied into tract tensors) and `tract cnn ms: ...` (the run)
//! per timed run, then writes frame 0's outputs to `DIR/tract_out<k>.f32` for the script to
//! compare with ONNX Runtime's.

use std::path::PathBuf;
use std::time::Instant;

use tract_onnx::prelude::*;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned()
}

fn read_f32(path: &PathBuf) -> TractResult<Vec<f32>> {
    let bytes = std::fs::read(path)?;
    Ok(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}

fn main() -> TractResult<()> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: kpbev-tract-peer --model M.onnx --inputs DIR --frames N [--repeat R] [--threads 1|2]";
    let model = PathBuf::from(arg(&args, "--model").ok_or_else(|| TractError::msg(usage))?);
    let dir = PathBuf::from(arg(&args, "--inputs").ok_or_else(|| TractError::msg(usage))?);
    let frames: usize = arg(&args, "--frames").ok_or_else(|| TractError::msg(usage))?.parse()?;
    let repeat: usize = arg(&args, "--repeat").map_or(Ok(1), |v| v.parse())?;
    let threads: usize = arg(&args, "--threads").map_or(Ok(1), |v| v.parse())?;
    if threads > 1 {
        tract_linalg::multithread::set_default_executor(tract_linalg::multithread::Executor::multithread(threads));
    }
    // The ONNX file has static input shapes (the exporter's grids), so the model optimises as is.
    let typed = tract_onnx::onnx().model_for_path(&model)?.into_optimized()?;
    let shapes: Vec<Vec<usize>> = (0..typed.inputs.len())
        .map(|i| {
            let fact = typed.input_fact(i)?;
            fact.shape
                .as_concrete()
                .map(|s| s.to_vec())
                .ok_or_else(|| TractError::msg(format!("input {i} has a symbolic shape")))
        })
        .collect::<TractResult<_>>()?;
    let plan = typed.into_runnable()?;
    let grids: Vec<Vec<Vec<f32>>> = (0..frames)
        .map(|f| (0..shapes.len()).map(|g| read_f32(&dir.join(format!("f{f}_g{g}.f32")))).collect())
        .collect::<TractResult<_>>()?;
    let feed = |f: usize| -> TractResult<TVec<TValue>> {
        grids[f].iter().zip(&shapes).map(|(v, s)| Ok(Tensor::from_shape(s, v)?.into())).collect()
    };
    // Warm-up: two frames, as the script does for the other runtimes.
    for f in 0..frames.min(2) {
        plan.run(feed(f)?)?;
    }
    let (mut feed_ms, mut run_ms) = (Vec::new(), Vec::new());
    for _ in 0..repeat {
        for f in 0..frames {
            let t0 = Instant::now();
            let inputs = feed(f)?;
            let t1 = Instant::now();
            plan.run(inputs)?;
            let t2 = Instant::now();
            feed_ms.push((t1 - t0).as_secs_f64() * 1e3);
            run_ms.push((t2 - t1).as_secs_f64() * 1e3);
        }
    }
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(" ");
    println!("tract feed ms: {}", list(&feed_ms));
    println!("tract cnn ms: {}", list(&run_ms));
    for (k, out) in plan.run(feed(0)?)?.iter().enumerate() {
        let v = out.to_plain_array_view::<f32>()?;
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        std::fs::write(dir.join(format!("tract_out{k}.f32")), bytes)?;
    }
    Ok(())
}
