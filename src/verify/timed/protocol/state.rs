//! The timed checker's discrete state as bytes: [`Full`] encoded and decoded.

use super::*;

impl ProtocolTimed<'_> {
    /// Encode a decoded state.
    pub fn encode(&self, f: &Full) -> Box<[u8]> {
        let mut v = Vec::with_capacity(64);
        for i in 0..self.m.n_inst {
            let x = &f.s.inst[i];
            let nv = self.m.sys.automaton(i).vars.len();
            v.push(x.state.0);
            v.extend_from_slice(&x.running.to_le_bytes());
            v.extend(x.vars[..nv].iter().map(|&b| b as u8));
            v.push(f.man[i]);
        }
        for c in 0..self.m.chans.len() {
            let q = &f.s.ch[c];
            v.push(q.len);
            for k in 0..q.len as usize {
                v.extend_from_slice(&q.items[k].to_le_bytes());
            }
        }
        v.push(f.nominal as u8);
        let nb = self.withins.len().div_ceil(8);
        v.extend_from_slice(&f.armed.to_le_bytes()[..nb]);
        v.into_boxed_slice()
    }

    /// Decode an encoded state.
    pub fn decode(&self, b: &[u8]) -> Full {
        let mut f = Full {
            s: self.m.initial(),
            man: [0; MAX_INST],
            nominal: true,
            armed: 0,
        };
        let mut p = 0;
        for i in 0..self.m.n_inst {
            let nv = self.m.sys.automaton(i).vars.len();
            let x = &mut f.s.inst[i];
            x.state = StateId(b[p]);
            x.running = u16::from_le_bytes([b[p + 1], b[p + 2]]);
            p += 3;
            x.vars = [0; MAX_VARS];
            for k in 0..nv {
                x.vars[k] = b[p + k] as i8;
            }
            p += nv;
            f.man[i] = b[p];
            p += 1;
        }
        for c in 0..self.m.chans.len() {
            let q = &mut f.s.ch[c];
            q.len = b[p];
            p += 1;
            q.items = [0; MAX_CAP];
            for k in 0..q.len as usize {
                q.items[k] = u16::from_le_bytes([b[p], b[p + 1]]);
                p += 2;
            }
        }
        f.nominal = b[p] != 0;
        p += 1;
        let nb = self.withins.len().div_ceil(8);
        let mut a = [0u8; 8];
        a[..nb].copy_from_slice(&b[p..p + nb]);
        f.armed = u64::from_le_bytes(a);
        f
    }
}
