//! LSTM + linear head parameters, laid out exactly as PyTorch stores them.
//!
//! `weight_ih` [4H, I], `weight_hh` [4H, H], `bias_ih` [4H], `bias_hh` [4H] with the gates in
//! PyTorch's order i, f, g, o; the head `weight` [O, H], `bias` [O]. All row-major f32.

/// Parameters of a one-layer LSTM with a linear head applied at every step.
#[derive(Debug, Clone, PartialEq)]
pub struct LstmWeights {
    /// Inputs per step (I).
    pub input: usize,
    /// Hidden units (H).
    pub hidden: usize,
    /// Outputs per step (O).
    pub output: usize,
    /// [4H, I].
    pub weight_ih: Vec<f32>,
    /// [4H, H].
    pub weight_hh: Vec<f32>,
    /// [4H].
    pub bias_ih: Vec<f32>,
    /// [4H].
    pub bias_hh: Vec<f32>,
    /// [O, H].
    pub head_weight: Vec<f32>,
    /// [O].
    pub head_bias: Vec<f32>,
}

impl LstmWeights {
    /// All-zero parameters of the given size.
    pub fn zeros(input: usize, hidden: usize, output: usize) -> Self {
        LstmWeights {
            input,
            hidden,
            output,
            weight_ih: vec![0.0; 4 * hidden * input],
            weight_hh: vec![0.0; 4 * hidden * hidden],
            bias_ih: vec![0.0; 4 * hidden],
            bias_hh: vec![0.0; 4 * hidden],
            head_weight: vec![0.0; output * hidden],
            head_bias: vec![0.0; output],
        }
    }

    /// PyTorch's default initialisation: every parameter uniform in ±1/√H (the head: ±1/√H
    /// too, as `nn.Linear(H, O)` does), from a deterministic seed.
    pub fn init(input: usize, hidden: usize, output: usize, seed: u64) -> Self {
        let mut w = Self::zeros(input, hidden, output);
        let k = 1.0 / (hidden as f64).sqrt();
        let mut s = seed ^ 0x2545_F491_4F6C_DD1D;
        let mut next = || {
            // xorshift64*: enough for initial weights, and the same on every platform.
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            let u = (s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
            ((2.0 * u - 1.0) * k) as f32
        };
        for v in w.params_mut() {
            v.iter_mut().for_each(|x| *x = next());
        }
        w
    }

    /// The parameter tensors in a fixed order (ih, hh, b_ih, b_hh, head w, head b).
    pub fn params(&self) -> [&Vec<f32>; 6] {
        [
            &self.weight_ih,
            &self.weight_hh,
            &self.bias_ih,
            &self.bias_hh,
            &self.head_weight,
            &self.head_bias,
        ]
    }

    /// The parameter tensors, mutable, in the order of `params`.
    pub fn params_mut(&mut self) -> [&mut Vec<f32>; 6] {
        [
            &mut self.weight_ih,
            &mut self.weight_hh,
            &mut self.bias_ih,
            &mut self.bias_hh,
            &mut self.head_weight,
            &mut self.head_bias,
        ]
    }

    /// Checks that every tensor has the size its shape implies.
    pub fn check(&self) -> Result<(), String> {
        let (i, h, o) = (self.input, self.hidden, self.output);
        let want = [4 * h * i, 4 * h * h, 4 * h, 4 * h, o * h, o];
        for ((name, t), n) in [
            "weight_ih",
            "weight_hh",
            "bias_ih",
            "bias_hh",
            "head.weight",
            "head.bias",
        ]
        .iter()
        .zip(self.params())
        .zip(want)
        {
            if t.len() != n {
                return Err(format!("{name} has {} values, expected {n}", t.len()));
            }
            if t.iter().any(|v| !v.is_finite()) {
                return Err(format!("{name} contains NaN or infinite values"));
            }
        }
        Ok(())
    }

    /// A 64-bit FNV-1a hash of every parameter's bits: the model id published with predictions.
    pub fn fingerprint(&self) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        for t in self.params() {
            for v in t.iter() {
                for b in v.to_le_bytes() {
                    h ^= b as u64;
                    h = h.wrapping_mul(0x0000_0100_0000_01b3);
                }
            }
        }
        h
    }
}
