use gy_detect::arch::Architecture;
use gy_detect::config::ModelConfig;
use gy_detect::train::{Batch, Graph, TrainModel};
fn main() {
    let name = std::env::args().nth(1).unwrap_or("gy".into());
    let bs: usize = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(8);
    let sz: usize = std::env::args().nth(3).map(|s| s.parse().unwrap()).unwrap_or(320);
    let arch = Architecture::from_config(&ModelConfig::load(&name).unwrap(), Some(3)).unwrap();
    let mut m = TrainModel::new(arch, 1);
    let input = Batch {
        data: vec![0.5; bs * 3 * sz * sz],
        ..Batch::zeros(bs, 3, sz, sz)
    };
    for _ in 0..3 {
        let t = std::time::Instant::now();
        let mut g = Graph::new(true);
        let heads = m.forward(&mut g, input.clone());
        let tf = t.elapsed();
        let seeds = heads.iter().map(|h| (h.id, g.value(h.id).clone())).collect();
        g.backward(&mut m.params, seeds);
        println!(
            "fwd {:?} total {:?} per image {:?}",
            tf,
            t.elapsed(),
            t.elapsed() / bs as u32
        );
    }
}
