<PlusConfiguration version="2.7">
  <CoordinateDefinitions>
    <Transform From="Image" To="Probe" Matrix="0.1 0 0 1  0 0.1 0 2  0 0 0.1 3  0 0 0 1"/>
  </CoordinateDefinitions>
  <VolumeReconstruction OutputSpacing="0.3 0.3 0.3" ClipRectangleOrigin="1 2" ClipRectangleSize="10 8"
      Interpolation="LINEAR" CompoundingMode="MEAN" FillHoles="On" ReferenceCoordinateFrame="Reference"
      ImageCoordinateFrame="Image">
    <HoleFilling>
      <HoleFillingElement Type="STICK" StickLengthLimit="7" NumberOfSticksToUse="3"/>
      <HoleFillingElement Type="GAUSSIAN" Size="5" Stdev="1.5" MinimumKnownVoxelsRatio="0.25"/>
    </HoleFilling>
  </VolumeReconstruction>
</PlusConfiguration>
