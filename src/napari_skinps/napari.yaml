name: napari-skinps
display_name: napari-skinps
visibility: public
categories: ["IO", "Dataset", "Visualization"]
contributions:
  commands:
    - id: napari-skinps.get_reader
      title: Open a photometric-stereo acquisition (.skinps.tif, DiLiGenT folder, UW list file)
      python_name: napari_skinps._napari.reader:get_reader
    - id: napari-skinps.write_acquisition
      title: Save an acquisition as .skinps.tif
      python_name: napari_skinps._napari.writer:write_acquisition
    - id: napari-skinps.write_height
      title: Save a height map as float32 TIFF
      python_name: napari_skinps._napari.writer:write_height
    - id: napari-skinps.sample_skin_forehead
      title: Load the synthetic forehead skin patch
      python_name: napari_skinps._napari.sample_data:skin_forehead
    - id: napari-skinps.sample_chart_photo
      title: Load a ColorChecker chart photograph (for the Calibration dock)
      python_name: napari_skinps._napari.sample_data:chart_photo
    - id: napari-skinps.sample_polarised_skin
      title: Load a polarised skin capture (for the Polarisation dock)
      python_name: napari_skinps._napari.sample_data:polarised_skin
    - id: napari-skinps.sample_pigmented_skin
      title: Load a pigmented skin capture (nevi, erythema; for the Pigmentation dock)
      python_name: napari_skinps._napari.sample_data:pigmented_skin
    - id: napari-skinps.reconstruction_widget
      title: Photometric-stereo reconstruction dock
      python_name: napari_skinps._widgets.reconstruction:ReconstructionWidget
    - id: napari-skinps.capture_widget
      title: Capture dock (LED controller, camera, simulated rig)
      python_name: napari_skinps._widgets.capture:CaptureWidget
    - id: napari-skinps.measurement_widget
      title: Wrinkles & roughness dock (segmentation, labels, ROI measurement, export)
      python_name: napari_skinps._widgets.measurement:MeasurementWidget
    - id: napari-skinps.profiles_widget
      title: Height profiles dock (profile plot and ISO 4287 parameters along lines)
      python_name: napari_skinps._widgets.profiles:ProfilesWidget
    - id: napari-skinps.interreflection_widget
      title: Interreflection correction dock (segmentation / gradient-spread methods, before/after profile)
      python_name: napari_skinps._widgets.interreflection:InterreflectionWidget
    - id: napari-skinps.calibration_widget
      title: Calibration dock (ColorChecker CCM and ΔE2000, exposures, crosstalk, lights, flat field, pixel size, calibration file)
      python_name: napari_skinps._widgets.calibration:CalibrationWidget
    - id: napari-skinps.validation_widget
      title: Validation dock (register a reference height map, overlay, RMS and l2-norm table)
      python_name: napari_skinps._widgets.validation:ValidationWidget
    - id: napari-skinps.polarisation_widget
      title: Polarisation dock (specular/diffuse separation, DOP, Umov table, shape from specular)
      python_name: napari_skinps._widgets.polarisation:PolarisationWidget
    - id: napari-skinps.pigmentation_widget
      title: Pigmentation dock (melanin and haemoglobin maps from the albedo, ROI statistics)
      python_name: napari_skinps._widgets.pigmentation:PigmentationWidget
    - id: napari-skinps.study_widget
      title: Study dock (a study folder's acquisitions and status, their layers, before/after pairs, re-run one)
      python_name: napari_skinps._widgets.study:StudyWidget
  readers:
    - command: napari-skinps.get_reader
      filename_patterns: ["*.skinps.tif", "*.skinps.tiff", "*.txt"]
      accepts_directories: true
  writers:
    - command: napari-skinps.write_acquisition
      layer_types: ["image+", "labels?"]
      filename_extensions: [".skinps.tif"]
      display_name: napari-skinps acquisition
    - command: napari-skinps.write_height
      layer_types: ["image"]
      filename_extensions: [".tif", ".tiff"]
      display_name: height map (float32 TIFF, mm)
  sample_data:
    - command: napari-skinps.sample_skin_forehead
      key: skin_forehead
      display_name: Synthetic skin patch (forehead)
    - command: napari-skinps.sample_chart_photo
      key: chart_photo
      display_name: ColorChecker chart photograph (calibration)
    - command: napari-skinps.sample_polarised_skin
      key: polarised_skin
      display_name: Polarised skin capture (parallel + crossed)
    - command: napari-skinps.sample_pigmented_skin
      key: pigmented_skin
      display_name: Pigmented skin (melanin and haemoglobin maps known)
  widgets:
    - command: napari-skinps.reconstruction_widget
      display_name: Reconstruction
    - command: napari-skinps.capture_widget
      display_name: Capture
    - command: napari-skinps.measurement_widget
      display_name: Wrinkles & roughness
    - command: napari-skinps.profiles_widget
      display_name: Height profiles
    - command: napari-skinps.interreflection_widget
      display_name: Interreflection correction
    - command: napari-skinps.calibration_widget
      display_name: Calibration
    - command: napari-skinps.validation_widget
      display_name: Validation
    - command: napari-skinps.polarisation_widget
      display_name: Polarisation
    - command: napari-skinps.pigmentation_widget
      display_name: Pigmentation
    - command: napari-skinps.study_widget
      display_name: Study
