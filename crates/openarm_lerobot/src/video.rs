//! One camera's video: decoded frames → H.264 (OpenH264) → MP4 (`mp4`),
//! at a constant frame rate. Frame `i` of a file is stamped exactly
//! `i / fps` (track timescale `fps × 1000`, every sample 1000 ticks), which
//! is what LeRobot's decoder asks of a video (tolerance 1e-4 s).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mp4::{AvcConfig, MediaConfig, Mp4Config, Mp4Sample, Mp4Writer, TrackConfig, TrackType};
use openh264::OpenH264API;
use openh264::encoder::{
    Encoder, EncoderConfig, FrameRate, FrameType, IntraFramePeriod, QpRange, RateControlMode, SpsPpsStrategy,
};
use openh264::formats::{RgbSliceU8, YUVBuffer};

use crate::ExportError;

/// Samples per frame in the track's timescale.
const TICKS_PER_FRAME: u32 = 1000;

/// How the videos are encoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VideoOptions {
    /// The quantiser of every frame, 0..=51 (lower: better pictures,
    /// larger files). A constant quantiser keeps the quality the same
    /// whatever the scene, like the constant-quality modes LeRobot encodes
    /// with.
    pub qp: u8,
    /// A keyframe every this many frames (LeRobot encodes with 2: a random
    /// frame then decodes from at most one frame before it).
    pub keyframe_interval: u32,
}

impl Default for VideoOptions {
    fn default() -> Self {
        Self {
            qp: 26,
            keyframe_interval: 2,
        }
    }
}

/// NAL unit types that live in the `avcC` box, not in the samples.
const NAL_SPS: u8 = 7;
const NAL_PPS: u8 = 8;

/// Splits one Annex B NAL unit (with its start code) into type and payload.
fn strip_start_code(nal: &[u8]) -> &[u8] {
    if nal.starts_with(&[0, 0, 0, 1]) {
        &nal[4..]
    } else if nal.starts_with(&[0, 0, 1]) {
        &nal[3..]
    } else {
        nal
    }
}

/// An MP4 file being written for one camera.
pub struct VideoFile {
    path: PathBuf,
    width: usize,
    height: usize,
    fps: u32,
    options: VideoOptions,
    encoder: Encoder,
    writer: Option<Mp4Writer<BufWriter<File>>>,
    sps_pps: Option<(Vec<u8>, Vec<u8>)>,
    frames: u64,
    bytes: u64,
}

impl std::fmt::Debug for VideoFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoFile")
            .field("path", &self.path)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl VideoFile {
    /// Start `path` for `width` × `height` frames at `fps`.
    pub fn create(
        path: &Path,
        width: usize,
        height: usize,
        fps: u32,
        options: VideoOptions,
    ) -> Result<Self, ExportError> {
        let bad = |reason: String| ExportError::Video {
            path: path.to_owned(),
            reason,
        };
        if width == 0 || height == 0 || !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            return Err(bad(format!(
                "{width}×{height}: H.264 with 4:2:0 chroma needs an even, non-zero width and height"
            )));
        }
        if width > 3840 || height > 2160 {
            return Err(bad(format!("{width}×{height}: OpenH264 encodes at most 3840×2160")));
        }
        if options.qp > 51 {
            return Err(bad(format!("quantiser {}: H.264 takes 0..=51", options.qp)));
        }
        let config = EncoderConfig::new()
            .max_frame_rate(FrameRate::from_hz(fps as f32))
            .rate_control_mode(RateControlMode::Off)
            .qp(QpRange::new(options.qp, options.qp))
            // Every frame must come out: a skipped one would shift all later
            // frames off their timestamps.
            .skip_frames(false)
            .sps_pps_strategy(SpsPpsStrategy::ConstantId)
            .intra_frame_period(IntraFramePeriod::from_num_frames(options.keyframe_interval.max(1)));
        let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
            .map_err(|e| bad(format!("cannot start the H.264 encoder: {e}")))?;
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| bad(format!("cannot create the folder: {e}")))?;
        }
        Ok(Self {
            path: path.to_owned(),
            width,
            height,
            fps,
            options,
            encoder,
            writer: None,
            sps_pps: None,
            frames: 0,
            bytes: 0,
        })
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Encoded bytes written so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The options it encodes with.
    pub fn options(&self) -> VideoOptions {
        self.options
    }

    /// Append one frame (RGB, 8 bits per channel, row-major). It is shown
    /// from `frames() / fps` for `1 / fps` seconds.
    pub fn push_rgb(&mut self, rgb: &[u8]) -> Result<(), ExportError> {
        let bad = |reason: String| ExportError::Video {
            path: self.path.clone(),
            reason,
        };
        if rgb.len() != self.width * self.height * 3 {
            return Err(bad(format!(
                "a frame of {} bytes, expected {}×{}×3",
                rgb.len(),
                self.width,
                self.height
            )));
        }
        let yuv = YUVBuffer::from_rgb8_source(RgbSliceU8::new(rgb, (self.width, self.height)));
        let frame_index = self.frames;
        let stream = self
            .encoder
            .encode(&yuv)
            .map_err(|e| bad(format!("frame {frame_index}: the encoder failed: {e}")))?;
        let frame_type = stream.frame_type();
        if matches!(frame_type, FrameType::Skip | FrameType::Invalid) {
            return Err(bad(format!(
                "frame {frame_index}: the encoder skipped it ({frame_type:?})"
            )));
        }
        let is_sync = matches!(frame_type, FrameType::IDR);
        // Annex B NAL units → one AVCC sample (4-byte big-endian lengths);
        // SPS and PPS go to the avcC box (they repeat on every IDR, the same
        // bytes each time with ConstantId).
        let mut sample = Vec::new();
        let (mut sps, mut pps) = (None, None);
        for l in 0..stream.num_layers() {
            let Some(layer) = stream.layer(l) else { continue };
            for n in 0..layer.nal_count() {
                let Some(nal) = layer.nal_unit(n) else { continue };
                let nal = strip_start_code(nal);
                let Some(&first) = nal.first() else { continue };
                match first & 0x1f {
                    NAL_SPS => sps = Some(nal.to_vec()),
                    NAL_PPS => pps = Some(nal.to_vec()),
                    _ => {
                        let len = u32::try_from(nal.len()).map_err(|_| bad("a NAL unit over 4 GiB".into()))?;
                        sample.extend_from_slice(&len.to_be_bytes());
                        sample.extend_from_slice(nal);
                    }
                }
            }
        }
        if let (Some(sps), Some(pps)) = (sps, pps) {
            match &self.sps_pps {
                None => self.sps_pps = Some((sps, pps)),
                Some((s, p)) if *s == sps && *p == pps => {}
                Some(_) => {
                    return Err(bad(format!(
                        "frame {frame_index}: the encoder changed its parameter sets"
                    )));
                }
            }
        }
        if sample.is_empty() {
            return Err(bad(format!("frame {frame_index}: the encoder gave no picture")));
        }
        if self.writer.is_none() {
            let Some((sps, pps)) = self.sps_pps.clone() else {
                return Err(bad("the first frame came without SPS/PPS".into()));
            };
            self.writer = Some(self.start_file(sps, pps)?);
        }
        let writer = self.writer.as_mut().ok_or_else(|| bad("no writer".into()))?;
        self.bytes += sample.len() as u64;
        writer
            .write_sample(
                1,
                &Mp4Sample {
                    start_time: frame_index * u64::from(TICKS_PER_FRAME),
                    duration: TICKS_PER_FRAME,
                    rendering_offset: 0,
                    is_sync,
                    bytes: sample.into(),
                },
            )
            .map_err(|e| bad(format!("frame {frame_index}: {e}")))?;
        self.frames += 1;
        Ok(())
    }

    fn start_file(&self, sps: Vec<u8>, pps: Vec<u8>) -> Result<Mp4Writer<BufWriter<File>>, ExportError> {
        let bad = |reason: String| ExportError::Video {
            path: self.path.clone(),
            reason,
        };
        let file = File::create(&self.path).map_err(|e| bad(format!("cannot create: {e}")))?;
        let brand = |s: &str| s.parse().map_err(|_| bad(format!("bad brand {s}")));
        let config = Mp4Config {
            major_brand: brand("isom")?,
            minor_version: 512,
            compatible_brands: vec![brand("isom")?, brand("iso2")?, brand("avc1")?, brand("mp41")?],
            timescale: 1000,
        };
        let mut writer =
            Mp4Writer::write_start(BufWriter::new(file), &config).map_err(|e| bad(format!("cannot start: {e}")))?;
        let to_u16 = |v: usize| u16::try_from(v).map_err(|_| bad(format!("{v} px does not fit an MP4 header")));
        writer
            .add_track(&TrackConfig {
                track_type: TrackType::Video,
                timescale: self.fps * TICKS_PER_FRAME,
                language: "und".into(),
                media_conf: MediaConfig::AvcConfig(AvcConfig {
                    width: to_u16(self.width)?,
                    height: to_u16(self.height)?,
                    seq_param_set: sps,
                    pic_param_set: pps,
                }),
            })
            .map_err(|e| bad(format!("cannot add the video track: {e}")))?;
        Ok(writer)
    }

    /// Write the index (`moov`) and close the file; returns the frames in it.
    pub fn finish(mut self) -> Result<u64, ExportError> {
        let path = self.path.clone();
        let bad = |reason: String| ExportError::Video {
            path: path.clone(),
            reason,
        };
        let Some(mut writer) = self.writer.take() else {
            return Err(bad("no frame was written".into()));
        };
        writer.write_end().map_err(|e| bad(format!("cannot finish: {e}")))?;
        let file = writer
            .into_writer()
            .into_inner()
            .map_err(|e| bad(format!("cannot flush: {}", e.error())))?;
        file.sync_all().map_err(|e| bad(format!("cannot sync: {e}")))?;
        Ok(self.frames)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_codes_are_stripped() {
        assert_eq!(strip_start_code(&[0, 0, 0, 1, 0x67, 1]), &[0x67, 1]);
        assert_eq!(strip_start_code(&[0, 0, 1, 0x68, 2]), &[0x68, 2]);
        assert_eq!(strip_start_code(&[0x65, 3]), &[0x65, 3]);
    }

    #[test]
    fn odd_sizes_are_refused_with_the_reason() {
        let dir = tempfile::tempdir().expect("tempdir");
        let e =
            VideoFile::create(&dir.path().join("a.mp4"), 641, 480, 30, VideoOptions::default()).expect_err("odd width");
        assert!(e.to_string().contains("even"), "{e}");
    }
}
