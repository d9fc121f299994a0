//! A serde walk over any serialisable value that finds the first float that is not finite or
//! whose magnitude exceeds a ceiling, with its field path (`fleet.modules[0].start.x_m`).
//! Used at load time so that no NaN, infinity or absurd magnitude from a file reaches the
//! plant, the controller or a plot.

use serde::ser::{self, Serialize};
use std::fmt;

/// The first offending float: its field path and value.
#[derive(Clone, Debug, PartialEq)]
pub struct BadFloat {
    /// Dotted field path.
    pub path: String,
    /// The value.
    pub value: f64,
}

/// Walk `value`; return the first float that is non-finite or has |v| > `ceiling`.
pub fn first_bad_float<T: Serialize + ?Sized>(value: &T, ceiling: f64) -> Option<BadFloat> {
    let mut w = Walker {
        path: Vec::new(),
        ceiling,
        found: None,
    };
    let _ = value.serialize(&mut w);
    w.found
}

struct Walker {
    path: Vec<String>,
    ceiling: f64,
    found: Option<BadFloat>,
}

#[derive(Debug)]
struct Stop;

impl fmt::Display for Stop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("stop")
    }
}
impl std::error::Error for Stop {}
impl ser::Error for Stop {
    fn custom<T: fmt::Display>(_: T) -> Self {
        Stop
    }
}

impl Walker {
    fn float(&mut self, v: f64) -> Result<(), Stop> {
        if !(v.is_finite() && v.abs() <= self.ceiling) {
            let mut path = String::new();
            for p in &self.path {
                if !p.starts_with('[') && !path.is_empty() {
                    path.push('.');
                }
                path.push_str(p);
            }
            self.found = Some(BadFloat { path, value: v });
            return Err(Stop);
        }
        Ok(())
    }
    fn field<T: Serialize + ?Sized>(&mut self, name: String, v: &T) -> Result<(), Stop> {
        self.path.push(name);
        let r = v.serialize(&mut *self);
        self.path.pop();
        r
    }
}

/// Compound walker (sequences count their items).
struct Compound<'a> {
    w: &'a mut Walker,
    index: usize,
}

impl Compound<'_> {
    fn item<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Stop> {
        let i = self.index;
        self.index += 1;
        self.w.field(format!("[{i}]"), v)
    }
}

macro_rules! ok_prims {
    ($($f:ident: $t:ty),*) => { $(fn $f(self, _: $t) -> Result<(), Stop> { Ok(()) })* };
}

impl<'a> ser::Serializer for &'a mut Walker {
    type Ok = ();
    type Error = Stop;
    type SerializeSeq = Compound<'a>;
    type SerializeTuple = Compound<'a>;
    type SerializeTupleStruct = Compound<'a>;
    type SerializeTupleVariant = Compound<'a>;
    type SerializeMap = Compound<'a>;
    type SerializeStruct = Compound<'a>;
    type SerializeStructVariant = Compound<'a>;

    ok_prims!(serialize_bool: bool, serialize_i8: i8, serialize_i16: i16, serialize_i32: i32,
        serialize_i64: i64, serialize_u8: u8, serialize_u16: u16, serialize_u32: u32,
        serialize_u64: u64, serialize_char: char, serialize_str: &str, serialize_bytes: &[u8]);

    fn serialize_f32(self, v: f32) -> Result<(), Stop> {
        self.float(v as f64)
    }
    fn serialize_f64(self, v: f64) -> Result<(), Stop> {
        self.float(v)
    }
    fn serialize_none(self) -> Result<(), Stop> {
        Ok(())
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<(), Stop> {
        v.serialize(self)
    }
    fn serialize_unit(self) -> Result<(), Stop> {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), Stop> {
        Ok(())
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> Result<(), Stop> {
        Ok(())
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        v: &T,
    ) -> Result<(), Stop> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        v: &T,
    ) -> Result<(), Stop> {
        self.field(variant.to_string(), v)
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Compound<'a>, Stop> {
        Ok(Compound { w: self, index: 0 })
    }
    fn serialize_tuple(self, _: usize) -> Result<Compound<'a>, Stop> {
        Ok(Compound { w: self, index: 0 })
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Compound<'a>, Stop> {
        Ok(Compound { w: self, index: 0 })
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        _: usize,
    ) -> Result<Compound<'a>, Stop> {
        self.path.push(variant.to_string());
        Ok(Compound { w: self, index: 0 })
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Compound<'a>, Stop> {
        Ok(Compound { w: self, index: 0 })
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Compound<'a>, Stop> {
        Ok(Compound { w: self, index: 0 })
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        _: usize,
    ) -> Result<Compound<'a>, Stop> {
        self.path.push(variant.to_string());
        Ok(Compound { w: self, index: 0 })
    }
}

impl ser::SerializeSeq for Compound<'_> {
    type Ok = ();
    type Error = Stop;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Stop> {
        self.item(v)
    }
    fn end(self) -> Result<(), Stop> {
        Ok(())
    }
}
impl ser::SerializeTuple for Compound<'_> {
    type Ok = ();
    type Error = Stop;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Stop> {
        self.item(v)
    }
    fn end(self) -> Result<(), Stop> {
        Ok(())
    }
}
impl ser::SerializeTupleStruct for Compound<'_> {
    type Ok = ();
    type Error = Stop;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Stop> {
        self.item(v)
    }
    fn end(self) -> Result<(), Stop> {
        Ok(())
    }
}
impl ser::SerializeTupleVariant for Compound<'_> {
    type Ok = ();
    type Error = Stop;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Stop> {
        self.item(v)
    }
    fn end(self) -> Result<(), Stop> {
        self.w.path.pop();
        Ok(())
    }
}
impl ser::SerializeMap for Compound<'_> {
    type Ok = ();
    type Error = Stop;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, _: &T) -> Result<(), Stop> {
        Ok(())
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Stop> {
        self.item(v)
    }
    fn end(self) -> Result<(), Stop> {
        Ok(())
    }
}
impl ser::SerializeStruct for Compound<'_> {
    type Ok = ();
    type Error = Stop;
    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        v: &T,
    ) -> Result<(), Stop> {
        self.w.field(key.to_string(), v)
    }
    fn end(self) -> Result<(), Stop> {
        Ok(())
    }
}
impl ser::SerializeStructVariant for Compound<'_> {
    type Ok = ();
    type Error = Stop;
    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        v: &T,
    ) -> Result<(), Stop> {
        self.w.field(key.to_string(), v)
    }
    fn end(self) -> Result<(), Stop> {
        self.w.path.pop();
        Ok(())
    }
}

/// Where `path` (a dotted field path) was written in RON `text`, best effort: each named
/// component is looked up as `name:` after the previous one. Returns (line, column), 1-based.
pub fn locate(text: &str, path: &str) -> Option<(usize, usize)> {
    let mut pos = 0usize;
    let mut found = None;
    // an index [k] on one component: the next name is taken at its (k+1)-th occurrence
    let mut skip = 0usize;
    for comp in path.split('.') {
        let mut parts = comp.split('[');
        let name = parts.next().unwrap_or("");
        let index: usize = parts
            .next_back()
            .and_then(|s| s.trim_end_matches(']').parse().ok())
            .unwrap_or(0);
        if name.is_empty() || name.starts_with(char::is_uppercase) {
            skip = skip.max(index);
            continue;
        }
        let mut from = pos;
        let hit = loop {
            let p = text.get(from..)?.find(name)?;
            let s = from + p;
            let e = s + name.len();
            let ident = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
            let b = text.as_bytes();
            let before_ok = s == 0 || !ident(b[s - 1]);
            let after = text[e..].trim_start();
            if before_ok && after.starts_with(':') {
                if skip == 0 {
                    break s;
                }
                skip -= 1;
            }
            from = e;
        };
        pos = hit;
        found = Some(hit);
        skip = index;
    }
    let off = found?;
    let before = &text[..off];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(off + 1, |p| off - p);
    Some((line, col))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;

    #[derive(Serialize)]
    struct Inner {
        x_m: f64,
    }
    #[derive(Serialize)]
    enum E {
        V(Inner, f64),
    }
    #[derive(Serialize)]
    struct Outer {
        a: f64,
        v: Vec<Inner>,
        e: E,
    }

    #[test]
    fn finds_path_of_nan_and_huge() {
        let o = Outer {
            a: 1.0,
            v: vec![Inner { x_m: 0.0 }, Inner { x_m: f64::NAN }],
            e: E::V(Inner { x_m: 0.0 }, 0.0),
        };
        let b = first_bad_float(&o, 1e9).unwrap();
        assert_eq!(b.path, "v[1].x_m");
        let o = Outer {
            a: 1.0,
            v: vec![],
            e: E::V(Inner { x_m: 1e300 }, 0.0),
        };
        assert_eq!(first_bad_float(&o, 1e9).unwrap().path, "e.V[0].x_m");
        let o = Outer {
            a: 1.0,
            v: vec![],
            e: E::V(Inner { x_m: 1.0 }, 2.0),
        };
        assert!(first_bad_float(&o, 1e9).is_none());
    }

    #[test]
    fn locates_a_path_in_text() {
        let t = "(\n  a: 1,\n  fleet: (modules: [(x_m: 1), (x_m: 2)]),\n)";
        assert_eq!(locate(t, "fleet.modules[1].x_m"), Some((3, 32)));
        assert_eq!(locate(t, "fleet.modules[0].x_m"), Some((3, 22)));
    }
}
