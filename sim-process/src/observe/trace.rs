//! `trace.csv` (docs/model.md#run-files): one row per robot per tick, full f64 precision.

use super::{Sink, TickView};
use std::io::Write;

/// The header line.
pub const HEADER: &str =
    "t,robot,x,y,z,vx,vy,vz,ud_x,ud_y,ud_z,ua_x,ua_y,ua_z,b_x,b_y,b_z,uo_x,uo_y,uo_z,u_x,u_y,u_z,sigma,delta";

/// Writes the trace; the first I/O error is kept and reported by [`TraceWriter::finish`].
pub struct TraceWriter<W: Write> {
    out: W,
    error: Option<std::io::Error>,
}

impl<W: Write> TraceWriter<W> {
    /// Writes the header.
    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "{HEADER}")?;
        Ok(TraceWriter { out, error: None })
    }

    fn row(&mut self, v: &TickView) -> std::io::Result<()> {
        for (i, (s, c)) in v.states.iter().zip(v.commands).enumerate() {
            write!(self.out, "{},{}", v.t, i)?;
            for q in [s.x, s.v, c.ud, c.ua, c.b, c.uo, c.u] {
                write!(self.out, ",{},{},{}", q.x, q.y, q.z)?;
            }
            write!(self.out, ",{},", u8::from(c.sigma))?;
            if let Some(d) = c.delta {
                write!(self.out, "{d}")?;
            }
            writeln!(self.out)?;
        }
        Ok(())
    }

    /// Flushes and returns the writer, or the first error.
    pub fn finish(mut self) -> std::io::Result<W> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.out.flush()?;
        Ok(self.out)
    }
}

impl<W: Write> Sink for TraceWriter<W> {
    fn tick(&mut self, view: &TickView) {
        if self.error.is_none() {
            if let Err(e) = self.row(view) {
                self.error = Some(e);
            }
        }
    }
}
