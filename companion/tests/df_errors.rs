//! Bad input gets a clear error, never a panic.

mod df_common;

use companion::df::detect::SourceCount;
use companion::df::{DfConfig, DfError, DfPipeline, Snapshots, sample_covariance};
use df_common::*;
use rf_model::{Cf32, Direction, Source, Waveform};

fn good_block() -> Snapshots {
    let s = Source::new(Direction::new(30.0, 0.0), 10.0, Waveform::Gaussian);
    snapshots(&default_array(), &[s], 256, 1)
}

fn pipeline() -> DfPipeline {
    DfPipeline::new(&default_array(), DfConfig::default()).unwrap()
}

#[test]
fn nan_and_infinite_samples_are_named_by_position() {
    let mut x = good_block();
    x[(3, 17)] = Cf32::new(f32::NAN, 0.0);
    let e = pipeline().process(&x).unwrap_err();
    assert!(
        matches!(
            e,
            DfError::NonFiniteSample {
                element: 3,
                snapshot: 17,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("element 3, snapshot 17"), "{e}");
    let mut x = good_block();
    x[(0, 0)] = Cf32::new(0.0, f32::INFINITY);
    assert!(matches!(
        sample_covariance(&x),
        Err(DfError::NonFiniteSample {
            element: 0,
            snapshot: 0,
            ..
        })
    ));
}

#[test]
fn zero_snapshots_and_too_few_snapshots_are_refused() {
    let e = pipeline().process(&Snapshots::zeros(16, 0)).unwrap_err();
    assert_eq!(e, DfError::NoSnapshots { needed: 16 });
    assert!(e.to_string().contains("no snapshots"), "{e}");
    let x = good_block().columns(0, 10).into_owned();
    let e = pipeline().process(&x).unwrap_err();
    assert_eq!(
        e,
        DfError::TooFewSnapshots {
            got: 10,
            needed: 16,
            elements: 16
        }
    );
}

#[test]
fn more_sources_than_the_array_resolves_is_refused() {
    let e = DfPipeline::new(
        &default_array(),
        DfConfig {
            sources: SourceCount::Fixed(16),
            ..DfConfig::default()
        },
    )
    .unwrap_err();
    assert_eq!(
        e,
        DfError::TooManySources {
            requested: 16,
            elements: 16,
            max: 15
        }
    );
    assert!(
        e.to_string().contains("more than the array can resolve"),
        "{e}"
    );
}

#[test]
fn a_singular_covariance_is_refused() {
    // All zeros: a dead front end.
    let e = pipeline().process(&Snapshots::zeros(16, 256)).unwrap_err();
    assert!(matches!(e, DfError::SingularCovariance { .. }), "{e:?}");
    assert!(e.to_string().contains("singular"), "{e}");
    // Two channels carrying the same samples: no independent noise on them.
    let mut x = good_block();
    let row = x.row(0).into_owned();
    x.set_row(1, &row);
    let e = pipeline().process(&x).unwrap_err();
    assert!(matches!(e, DfError::SingularCovariance { .. }), "{e:?}");
}

#[test]
fn a_block_for_another_array_is_refused() {
    let x = Snapshots::from_element(8, 256, Cf32::new(1.0, 0.0));
    let e = pipeline().process(&x).unwrap_err();
    assert_eq!(
        e,
        DfError::ChannelMismatch {
            got: 8,
            expected: 16
        }
    );
}

#[test]
fn forward_backward_on_an_asymmetric_array_is_refused() {
    let mut array = default_array();
    array.elements[5].pos_m.x += 0.01;
    let e = DfPipeline::new(
        &array,
        DfConfig {
            forward_backward: true,
            ..DfConfig::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, DfError::NotCentroSymmetric { .. }), "{e:?}");
    assert!(e.to_string().contains("centro-symmetric"), "{e}");
}
