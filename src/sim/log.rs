//! The run log: decimated per-module rows, written as CSV.

use crate::math::Vec3;
use std::io::Write;

/// One logged sample of one module.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogRow {
    /// Time (s).
    pub t: f64,
    /// Module index.
    pub module: u32,
    /// True low-frequency pose η.
    pub eta: Vec3,
    /// True body velocity ν.
    pub nu: Vec3,
    /// Applied body force/moment τ.
    pub tau: Vec3,
    /// Reference pose η_d.
    pub eta_d: Vec3,
    /// Body-frame error [surge (m), sway (m), yaw (rad)].
    pub err: Vec3,
    /// Active manoeuvre (index into [`Log::modes`]).
    pub mode: u16,
}

/// All logged rows plus the names they refer to.
#[derive(Clone, Debug, Default)]
pub struct Log {
    /// Module names, by index.
    pub modules: Vec<String>,
    /// Manoeuvre names, by index.
    pub modes: Vec<String>,
    /// Rows in time order.
    pub rows: Vec<LogRow>,
}

impl Log {
    /// Rows of one module.
    pub fn module_rows(&self, m: u32) -> impl Iterator<Item = &LogRow> {
        self.rows.iter().filter(move |r| r.module == m)
    }

    /// Write CSV (deterministic formatting).
    pub fn write_csv<W: Write>(&self, mut w: W) -> std::io::Result<()> {
        writeln!(
            w,
            "t_s,module,mode,x_m,y_m,psi_rad,u_m_s,v_m_s,r_rad_s,tau_x_n,tau_y_n,tau_n_nm,x_d_m,y_d_m,psi_d_rad,e_surge_m,e_sway_m,e_yaw_rad"
        )?;
        for r in &self.rows {
            writeln!(
                w,
                "{:.3},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.5},{:.5},{:.5},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
                r.t,
                self.modules[r.module as usize],
                self.modes
                    .get(r.mode as usize)
                    .map(String::as_str)
                    .unwrap_or("?"),
                r.eta.x,
                r.eta.y,
                r.eta.z,
                r.nu.x,
                r.nu.y,
                r.nu.z,
                r.tau.x,
                r.tau.y,
                r.tau.z,
                r.eta_d.x,
                r.eta_d.y,
                r.eta_d.z,
                r.err.x,
                r.err.y,
                r.err.z
            )?;
        }
        Ok(())
    }
}
