//! Converter profiles and comedilib's raw-code conversions, mirrored for the emulated card.
//!
//! comedi_to_phys(code) = min + (max - min) code / maxdata, and NaN at code 0 and maxdata in
//! comedilib's default out-of-range behaviour; comedi_from_phys(v) = floor((v - min) / (max - min)
//! maxdata + 0.5), clamped to 0..=maxdata. The emulated card uses the same formulas so the same
//! code path (codes, then volts, then µm) runs against the emulator and against hardware.
use serde::{Deserialize, Serialize};

/// Bits and ranges of a DAQ card's analog input and output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConverterProfile {
    pub name: String,
    pub ai_bits: u32,
    pub ai_min_v: f64,
    pub ai_max_v: f64,
    pub ao_bits: u32,
    pub ao_min_v: f64,
    pub ao_max_v: f64,
}

impl ConverterProfile {
    /// PCI-1710: 12-bit AI at +-10 V (range 4), 12-bit AO at 0-10 V (docs/design.md, "DAQ and real time").
    pub fn pci1710() -> Self {
        ConverterProfile {
            name: "pci1710".into(),
            ai_bits: 12,
            ai_min_v: -10.0,
            ai_max_v: 10.0,
            ao_bits: 12,
            ao_min_v: 0.0,
            ao_max_v: 10.0,
        }
    }
    /// PCI-1716: the 16-bit part (AI +-10 V, AO 0-10 V).
    pub fn pci1716() -> Self {
        ConverterProfile { name: "pci1716".into(), ai_bits: 16, ao_bits: 16, ..Self::pci1710() }
    }
    pub fn by_name(name: &str) -> Result<Self, String> {
        match name.to_ascii_lowercase().as_str() {
            "pci1710" | "pci-1710" | "12bit" => Ok(Self::pci1710()),
            "pci1716" | "pci-1716" | "16bit" => Ok(Self::pci1716()),
            other => Err(format!("unknown DAQ profile `{other}` (expected pci1710, pci1716 or 16bit)")),
        }
    }
    pub fn validate(&self) -> Result<(), String> {
        for (what, bits) in [("ai_bits", self.ai_bits), ("ao_bits", self.ao_bits)] {
            if !(2..=24).contains(&bits) {
                return Err(format!("profile {}: {what} must be 2..=24, got {bits}", self.name));
            }
        }
        for (what, lo, hi) in [("ai", self.ai_min_v, self.ai_max_v), ("ao", self.ao_min_v, self.ao_max_v)] {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!("profile {}: {what} range [{lo}, {hi}] V is empty", self.name));
            }
        }
        Ok(())
    }
    pub fn ai(&self) -> Range {
        Range { min: self.ai_min_v, max: self.ai_max_v, maxdata: (1u32 << self.ai_bits) - 1 }
    }
    pub fn ao(&self) -> Range {
        Range { min: self.ao_min_v, max: self.ao_max_v, maxdata: (1u32 << self.ao_bits) - 1 }
    }
}

/// One converter's range table entry, as comedi_get_range + comedi_get_maxdata give it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub min: f64,
    pub max: f64,
    pub maxdata: u32,
}

impl Range {
    /// Volts of one code step.
    pub fn lsb(&self) -> f64 {
        (self.max - self.min) / self.maxdata as f64
    }
    /// comedi_to_phys with COMEDI_OOR_NAN.
    pub fn to_phys(&self, code: u32) -> f64 {
        if code == 0 || code >= self.maxdata {
            return f64::NAN;
        }
        self.min + (self.max - self.min) * code as f64 / self.maxdata as f64
    }
    /// comedi_from_phys: nearest code, saturating at the ends.
    pub fn from_phys(&self, v: f64) -> u32 {
        if v.is_nan() {
            return 0;
        }
        let s = (v - self.min) / (self.max - self.min) * self.maxdata as f64 + 0.5;
        if s <= 0.0 {
            0
        } else if s >= self.maxdata as f64 {
            self.maxdata
        } else {
            s as u32
        }
    }
    /// The volts a code stands for, without the out-of-range NaN (for a DAC's output).
    pub fn code_volts(&self, code: u32) -> f64 {
        self.min + (self.max - self.min) * code.min(self.maxdata) as f64 / self.maxdata as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_within_half_lsb() {
        let r = ConverterProfile::pci1710().ai();
        assert_eq!(r.maxdata, 4095);
        for i in 1..400 {
            let v = -9.9 + i as f64 * 0.0495;
            let c = r.from_phys(v);
            assert!((r.to_phys(c) - v).abs() <= 0.5 * r.lsb() + 1e-12, "v {v}");
        }
    }

    #[test]
    fn ends_are_nan_and_saturate() {
        let r = ConverterProfile::pci1716().ao();
        assert_eq!(r.maxdata, 65535);
        assert!(r.to_phys(0).is_nan());
        assert!(r.to_phys(65535).is_nan());
        assert_eq!(r.from_phys(-1.0), 0);
        assert_eq!(r.from_phys(11.0), 65535);
        assert_eq!(r.from_phys(f64::NAN), 0);
        assert_eq!(r.code_volts(0), 0.0);
        assert_eq!(r.code_volts(65535), 10.0);
    }

    #[test]
    fn bad_profiles_are_named() {
        assert!(ConverterProfile::by_name("pci9999").unwrap_err().contains("pci9999"));
        let p = ConverterProfile { ai_bits: 40, ..ConverterProfile::pci1710() };
        assert!(p.validate().unwrap_err().contains("ai_bits"));
    }
}
