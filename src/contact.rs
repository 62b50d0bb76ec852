//! Interim: replaced by the exact active-set solver.
#[derive(Debug, Clone)]
pub struct Workspace;
pub struct Solution {
    pub w: [f64; 3],
    pub exact: bool,
}
impl Workspace {
    pub fn new(_k: usize) -> Self {
        Workspace
    }
    pub fn solve(
        &mut self,
        m: [f64; 3],
        w_star: [f64; 3],
        g: &[[f64; 3]],
        c: &[f64],
        beta: &[f64],
        w0: [f64; 3],
    ) -> Solution {
        Solution {
            w: crate::dynamics::smooth_velocity_solve(m, w_star, g, c, beta, 1e-9, w0),
            exact: false,
        }
    }
}
